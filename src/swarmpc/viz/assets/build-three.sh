#!/usr/bin/env bash
# Rebuild three.bundle.min.js: three.js and its OrbitControls as one classic script that defines
# the global THREE, so that viewer.html can inline it (no ES-module imports, no network).
# Needs node and npm; run from anywhere: bash src/swarmpc/viz/assets/build-three.sh [VERSION]
set -euo pipefail
version="${1:-0.187.0}"
here="$(cd "$(dirname "$0")" && pwd)"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
cd "$work"
npm init -y >/dev/null
npm install --silent "three@$version" esbuild@0.28
cat > entry.js <<'JS'
export * from "three";
export { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";
JS
npx esbuild entry.js --bundle --minify --format=iife --global-name=THREE --legal-comments=inline --outfile=bundle.js
{
  echo "/* three.js ${version} (MIT, see three.LICENSE) + OrbitControls, bundled by build-three.sh */"
  cat bundle.js
} > "$here/three.bundle.min.js"
cp node_modules/three/LICENSE "$here/three.LICENSE"
echo "wrote $here/three.bundle.min.js"
