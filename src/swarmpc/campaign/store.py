"""A campaign's folder on disk: what it asks for, what it has done, what code did it.

- ``campaign.json``: written before the first trial, with the campaign's :class:`Plan` (the
  parameters that decide its trials, and the shard), the code's fingerprint and, once done, the
  elapsed time and failure count (``"complete": true``). ``--resume`` and ``merge`` read it.
- ``trials.csv``: one row per finished trial, appended the moment the trial ends, flushed and
  ``fsync``-ed (:class:`TrialLog`); a failed trial's scenario goes to ``failures/LABEL.toml``
  before its row, so a row never lacks its file. A campaign killed at any point keeps every
  finished trial; an unfinished last line (killed mid-write) is cut off when the log is reopened.
  Rows are in the order trials finished until the campaign completes, then rewritten in campaign
  order (formulation, N, trial) by an atomic replace.

The code's fingerprint (:func:`code_fingerprint`) is a SHA-256 of the swarmpc package's source
files, so two folders (or a folder and this process, or a Dask worker) agree on it exactly when
they ran the same code, whether or not it came from a git checkout.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import os
import subprocess
from functools import lru_cache
from pathlib import Path

from .generator import Conditions, TrialSpec
from .kinds import KINDS
from .runner import TRIAL_COLUMNS
from .summary import format_cell

KEY_COLUMNS = ("formulation", "agents", "trial")


class StoreError(Exception):
    """A folder that is not what the command needs (not a campaign, another campaign, unwritable)."""


@dataclasses.dataclass(frozen=True)
class Plan:
    """What decides a campaign's trials: parameters, plus which shard (``k`` of ``m``) this folder runs."""

    agents: tuple[int, ...]
    trials: int
    seed: int
    formulations: tuple[str, ...]
    duration: float
    conditions: Conditions = Conditions()
    overrides: tuple = ()
    shard: tuple[int, int] = (1, 1)
    kind: str = "follow"  # :data:`swarmpc.campaign.kinds.KINDS`
    crossing_rule: bool = False  # goal kinds, safe formulation: [avoidance] crossing_rule = true

    def all_specs(self) -> list[TrialSpec]:
        """Every trial of the whole campaign, formulation-major (the order of the final trials.csv)."""
        return [TrialSpec(f, n, t, self.seed, self.duration, self.conditions, tuple(self.overrides), self.kind,
                          self.crossing_rule)
                for f in self.formulations for n in self.agents for t in range(self.trials)]

    def specs(self) -> list[TrialSpec]:
        """This shard's trials: every m-th trial of the campaign from the k-th on (disjoint, covering)."""
        k, m = self.shard
        return self.all_specs()[k - 1::m]

    def parameters(self) -> dict:
        """The campaign's parameters as JSON (the shard left out: shards of one campaign share them)."""
        return {"kind": self.kind, "crossing_rule": self.crossing_rule,
                "agents": list(self.agents), "trials": self.trials, "seed": self.seed,
                "formulations": list(self.formulations), "duration_s": self.duration,
                "conditions": dataclasses.asdict(self.conditions), "overrides": [list(o) for o in self.overrides]}

    @classmethod
    def from_meta(cls, meta: dict) -> Plan:
        p = parameters_of(meta)
        if p["kind"] not in KINDS:
            raise ValueError(f"kind {p['kind']!r} is not one of {', '.join(KINDS)}")
        return cls(tuple(int(n) for n in p["agents"]), int(p["trials"]), int(p["seed"]), tuple(p["formulations"]),
                   float(p["duration_s"]), Conditions(**p["conditions"]),
                   tuple(tuple(o) for o in p["overrides"]), tuple(meta.get("shard") or (1, 1)), str(p["kind"]),
                   bool(p["crossing_rule"]))


PARAMETER_KEYS = ("kind", "crossing_rule", "agents", "trials", "seed", "formulations", "duration_s", "conditions",
                  "overrides")


def parameters_of(meta: dict) -> dict:
    """The parameters recorded in a campaign.json (top-level keys); a record without ``kind`` is a
    follow campaign (without the crossing rule), as every campaign was before kinds existed."""
    defaults = {"kind": "follow", "crossing_rule": False}
    return {k: meta[k] if k in meta or k not in defaults else defaults[k] for k in PARAMETER_KEYS}


def key_of(row: dict) -> tuple[str, int, int]:
    return (str(row["formulation"]), int(row["agents"]), int(row["trial"]))


def spec_key(spec: TrialSpec) -> tuple[str, int, int]:
    return (spec.formulation, spec.agents, spec.trial)


@lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """SHA-256 over the package's source (``*.py``, ``*.toml``) by relative path."""
    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.suffix in (".py", ".toml") and p.is_file()):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def code_version() -> dict:
    """The fingerprint, and the git commit and modified files where the package is a checkout."""
    root = Path(__file__).resolve().parents[3]
    out = {"fingerprint": code_fingerprint(), "commit": None, "modified_files": []}
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10)
        if head.returncode == 0:
            out.update(commit=head.stdout.strip(), modified_files=[line[3:] for line in dirty.stdout.splitlines()])
    except (OSError, subprocess.SubprocessError):
        pass
    return out


def read_meta(folder: Path, option: str) -> dict:
    """campaign.json of ``folder``, or :class:`StoreError` naming ``option`` if it is not a campaign."""
    path = folder / "campaign.json"
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
        Plan.from_meta(meta)
        meta["code"]["fingerprint"]
    except FileNotFoundError:
        raise StoreError(f"{option} {folder}: not a campaign folder (no campaign.json)") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise StoreError(f"{option} {folder}: campaign.json is not a campaign's record "
                         f"({type(exc).__name__}: {exc})") from None
    return meta


def write_json(path: Path, data: dict) -> None:
    """Write ``path`` atomically (a temporary sibling, synced, then renamed over it)."""
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w", encoding="utf-8") as fh:
        fh.write(json.dumps(data, indent=2) + "\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def csv_line(values) -> str:
    buf = io.StringIO()
    csv.writer(buf).writerow(values)
    return buf.getvalue()


def row_line(row: dict) -> str:
    """A row as one trials.csv line (typed values formatted, text as it is)."""
    return csv_line([v if isinstance(v := row.get(c), str) else format_cell(v) for c in TRIAL_COLUMNS])


def read_rows(path: Path, option: str) -> list[dict]:
    """Complete rows of a trials.csv, as strings; an unfinished last line is ignored."""
    if not path.exists():
        return []
    text = path.read_text(encoding="utf-8")
    text = text[:text.rfind("\n") + 1]
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    if header is None:
        return []
    if tuple(header) != TRIAL_COLUMNS:
        raise StoreError(f"{option} {path.parent}: trials.csv has other columns than this version writes")
    rows = [dict(zip(TRIAL_COLUMNS, values)) for values in reader if len(values) == len(TRIAL_COLUMNS)]
    try:
        for row in rows:
            key_of(row)
    except ValueError:
        raise StoreError(f"{option} {path.parent}: trials.csv has a row without formulation, agents, trial") from None
    return rows


class TrialLog:
    """trials.csv open for appending: each :meth:`append` is on disk (synced) when it returns."""

    def __init__(self, path: Path):
        existing = path.read_bytes() if path.exists() else b""
        cut = existing.rfind(b"\n") + 1
        if cut < len(existing):  # an unfinished line from a campaign killed while writing it
            with path.open("r+b") as fh:
                fh.truncate(cut)
        self._fh = path.open("a", encoding="utf-8", newline="")
        if cut == 0:
            self._write(csv_line(TRIAL_COLUMNS))

    def _write(self, line: str) -> None:
        self._fh.write(line)
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def append(self, row: dict) -> None:
        self._write(row_line(row))

    def close(self) -> None:
        self._fh.close()


def write_rows(path: Path, rows: list[dict]) -> None:
    """Replace trials.csv with ``rows`` at once (temporary sibling, synced, renamed)."""
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w", encoding="utf-8", newline="") as fh:
        fh.write(csv_line(TRIAL_COLUMNS) + "".join(row_line(r) for r in rows))
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
