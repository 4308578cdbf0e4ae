"""``make mutate``: apply each semantic mutant of :mod:`mutants` to a temporary copy of the
repository (never to the working tree), run its tests there, and write a report of which were
caught, by which tests, and which survived (and why they are equivalent).

    python tools/mutate/run.py [--only NAME ...] [--report docs/mutation.md] [--timeout S]

The copy holds the tracked and untracked (not ignored) files of the working tree, so uncommitted
work is tested too. Its tests import the copy's ``src`` (PYTHONPATH); numba caches its kernels in
the copy's own ``__pycache__`` folders. A compiled kernel inlines the kernels it calls, and its
cache does not know when a callee's file changed: so before a mutant of a file with compiled code
(and after one) every numba cache of the copy is deleted, and the mutant pays the compile (a
minute or two). One mutant runs at a time. First the union of all mutants' tests runs on the
unmutated copy: they must pass, or nothing is reported.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from mutants import GOLDEN, MUTANTS, Mutant  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
FAILED = re.compile(r"^(FAILED|ERROR) (\S+)", re.M)
NOTES = "<!-- written by hand from here on; tools/mutate/run.py keeps it -->"


def copy_repo(dest: Path) -> None:
    """The working tree's tracked and untracked, not ignored, files into ``dest``."""
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT, check=True,
                           capture_output=True).stdout.decode().split("\0")
    for name in filter(None, files):
        src = ROOT / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)


def wipe_numba_caches(copy: Path) -> None:
    for cache in list(copy.rglob("*.nbi")) + list(copy.rglob("*.nbc")):
        cache.unlink()


def compiled(path: Path) -> bool:
    return "@njit" in path.read_text(encoding="utf-8")


def run_tests(copy: Path, tests: tuple[str, ...], options: tuple[str, ...], timeout: float) -> tuple[str, list[str], float]:
    """("passed" | "failed" | "timeout", the failed tests, seconds)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_CACHE_DIR")}
    env["PYTHONPATH"] = str(copy / "src")
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    deselect = " and ".join(f"not {g}" for g in GOLDEN)
    cmd = [sys.executable, "-m", "pytest", "-q", "-rfE", "-p", "no:cacheprovider", "-k", deselect, *options, *tests]
    t0 = time.perf_counter()
    try:
        out = subprocess.run(cmd, cwd=copy, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return "timeout", [], time.perf_counter() - t0
    elapsed = time.perf_counter() - t0
    failed = [m.group(2) for m in FAILED.finditer(out.stdout)]
    if out.returncode == 0:
        return "passed", [], elapsed
    if not failed:  # a collection error or a crash: say so
        failed = ["(pytest exit %d: %s)" % (out.returncode, (out.stdout + out.stderr).strip().splitlines()[-1:])]
    return "failed", failed, elapsed


def check_imports_copy(copy: Path) -> None:
    env = dict(os.environ, PYTHONPATH=str(copy / "src"))
    where = subprocess.run([sys.executable, "-c", "import swarmpc; print(swarmpc.__file__)"], env=env,
                           capture_output=True, text=True, check=True).stdout.strip()
    if not Path(where).resolve().is_relative_to(copy.resolve()):
        raise SystemExit(f"the copy's tests would import {where}, not the copy: stopping")


def apply(copy: Path, mutant: Mutant) -> str:
    """Apply the mutant in the copy; returns the original text."""
    path = copy / mutant.path
    text = path.read_text(encoding="utf-8")
    new = text
    for old, repl in mutant.edits:
        if new.count(old) != 1:
            raise SystemExit(f"mutant {mutant.name}: {old!r} occurs {new.count(old)} times in {mutant.path}")
        new = new.replace(old, repl)
    path.write_text(new, encoding="utf-8")
    return text


def report(results: list[dict], baseline: float, path: Path) -> None:
    caught = [r for r in results if r["status"] != "passed"]
    survived = [r for r in results if r["status"] == "passed"]
    lines = [
        "# Mutation testing",
        "",
        "`make mutate` (`tools/mutate/run.py`) puts each deliberate bug of `tools/mutate/mutants.py` into a",
        "temporary copy of the repository, one at a time, and runs the tests chosen for it there, with the",
        f"golden-value pins deselected ({', '.join(GOLDEN)}): a mutant counts as caught only when a test",
        "that checks a property fails. It is not part of `make test`.",
        "",
        f"Last run: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {len(results)} mutants, "
        f"{len(caught)} caught, {len(survived)} survived; the unmutated copy passed the union of their tests "
        f"in {baseline:.0f} s.",
        "",
        "| mutant | what it breaks | file | result | caught by | s |",
        "|---|---|---|---|---|---|",
    ]
    for r in results:
        m = r["mutant"]
        by = "<br>".join(f"`{t}`" for t in r["failed"][:6]) + (f"<br>(+{len(r['failed']) - 6} more)"
                                                              if len(r["failed"]) > 6 else "")
        lines.append(f"| `{m.name}` | {m.kind} | `{m.path}` | {r['status'] if r['status'] != 'failed' else 'caught'} "
                     f"| {by or ('-' if r['status'] == 'passed' else 'timeout')} | {r['seconds']:.0f} |")
    lines += ["", "## Survivors", ""]
    if not survived:
        lines.append("None.")
    for r in survived:
        m = r["mutant"]
        lines.append(f"- `{m.name}` ({m.kind}): {m.equivalent or 'NOT EXPLAINED: a gap in the tests.'}")
    path.parent.mkdir(parents=True, exist_ok=True)
    old = path.read_text(encoding="utf-8") if path.exists() else ""
    kept = old[old.index(NOTES):] if NOTES in old else NOTES + "\n"  # the hand-written part stays
    path.write_text("\n".join(lines) + "\n\n" + kept, encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--only", nargs="*", help="mutant names (default: all)")
    p.add_argument("--report", default=str(ROOT / "docs" / "mutation.md"))
    p.add_argument("--timeout", type=float, default=1200.0, help="seconds per mutant (a hang counts as caught)")
    p.add_argument("--keep", action="store_true", help="keep the temporary copy")
    args = p.parse_args(argv)
    chosen = [m for m in MUTANTS if not args.only or m.name in args.only]
    tmp = Path(tempfile.mkdtemp(prefix="swarmpc-mutate-"))
    copy = tmp / "repo"
    try:
        copy_repo(copy)
        check_imports_copy(copy)
        for m in chosen:  # every edit applies (exactly once) before anything runs
            (copy / m.path).write_text(apply(copy, m), encoding="utf-8")
        union = tuple(dict.fromkeys(t for m in chosen for t in m.tests))
        print(f"baseline: {len(union)} test targets on the unmutated copy ...", flush=True)
        status, failed, baseline = run_tests(copy, union, (), args.timeout * 2)
        if status != "passed":
            print(f"the unmutated copy fails ({status}): {failed}", flush=True)
            return 1
        print(f"  passed in {baseline:.0f} s", flush=True)
        results, dirty = [], False
        for m in chosen:
            path = copy / m.path
            if dirty or compiled(path):
                wipe_numba_caches(copy)
            original = apply(copy, m)
            try:
                status, failed, seconds = run_tests(copy, m.tests, m.options, args.timeout)
            finally:
                path.write_text(original, encoding="utf-8")
            dirty = compiled(path)
            results.append({"mutant": m, "status": status, "failed": failed, "seconds": seconds})
            print(f"{m.name:32s} {'SURVIVED' if status == 'passed' else 'caught':8s} {seconds:6.0f} s  "
                  f"{', '.join(failed[:3])}", flush=True)
            report(results, baseline, Path(args.report))
        caught = sum(r["status"] != "passed" for r in results)
        print(f"{caught}/{len(results)} caught; report: {args.report}", flush=True)
        return 0
    finally:
        if args.keep:
            print(f"copy kept at {copy}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    raise SystemExit(main())
