"""Load scenarios from built-in names or TOML files; write them back with defaults filled in."""

from __future__ import annotations

import json
import tomllib
from importlib import resources
from pathlib import Path

import tomli_w
from pydantic import ValidationError

from .presets import apply_preset
from .schema import REFERENCE_TYPES, Scenario

CASES_PACKAGE = "swarmpc.scenario.cases"


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message names the key and what was expected."""


def builtin_names() -> list[str]:
    """Names of the scenarios shipped inside the package."""
    files = resources.files(CASES_PACKAGE)
    return sorted(p.name[: -len(".toml")] for p in files.iterdir() if p.name.endswith(".toml"))


def builtin_text(name: str) -> str:
    return resources.files(CASES_PACKAGE).joinpath(f"{name}.toml").read_text(encoding="utf-8")


def _format_loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in REFERENCE_TYPES:  # discriminated-union tag, not a key
            continue
        else:
            out += ("." if out else "") + str(part)
    return out or "(top level)"


def _allowed_keys(loc: tuple) -> list[str]:
    """Keys accepted by the table that holds ``loc`` (the unknown key's location)."""
    from pydantic import BaseModel

    model: type[BaseModel] = Scenario
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        if part in REFERENCE_TYPES:
            model = REFERENCE_TYPES[part]
            continue
        field = model.model_fields.get(str(part))
        if field is None:
            break
        ann = field.annotation
        args = getattr(ann, "__args__", ())
        cand = [a for a in (ann, *args) if isinstance(a, type) and issubclass(a, BaseModel)]
        if cand:
            model = cand[0]
    return sorted(model.model_fields)


def _describe(err: dict) -> str:
    loc = _format_loc(tuple(err.get("loc", ())))
    kind = err.get("type", "")
    msg = err.get("msg", "invalid value")
    if kind == "extra_forbidden":
        return f"{loc}: unknown key; expected one of: {', '.join(_allowed_keys(err.get('loc', ())))}"
    if kind == "missing":
        return f"{loc}: missing required key"
    msg = msg.replace("a valid array", "a list (TOML array)")
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    given = err.get("input")
    if kind != "value_error" and not isinstance(given, (dict, list)) and given is not None:
        return f"{loc}: {msg} (got {given!r})"
    return f"{loc}: {msg}" if loc != "(top level)" else msg


def parse_scenario(data: dict, origin: str = "scenario") -> Scenario:
    """Validate a parsed TOML table into a :class:`Scenario`, or raise :class:`ScenarioError`."""
    try:
        # Strict JSON-mode validation: TOML arrays become tuples, but a string is never read as a
        # number or a bool, and NaN/inf are rejected.
        return Scenario.model_validate_json(json.dumps(apply_preset(data), default=str), strict=True)
    except ValidationError as exc:
        errors = exc.errors()
        first = _describe(errors[0])
        more = f" (and {len(errors) - 1} more problem(s))" if len(errors) > 1 else ""
        raise ScenarioError(f"{origin}: {first}{more}") from None


def loads_scenario(text: str, origin: str = "scenario") -> Scenario:
    """Parse TOML text into a validated scenario."""
    if text.startswith("\ufeff"):
        text = text[1:]
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{origin}: not valid TOML: {exc}") from None
    return parse_scenario(data, origin)


#: Scenario files larger than this are refused before they are read (a scenario is a few kB).
MAX_FILE_BYTES = 10 * 1024 * 1024


def _decode(raw: bytes, origin: str) -> str:
    """UTF-8 text (a leading byte-order mark is dropped); a bad byte is named with its line."""
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ScenarioError(f"{origin}: line {line}: byte 0x{raw[exc.start]:02x} is not UTF-8; "
                            "expected a UTF-8 text file") from None


def read_scenario_text(source: str | Path) -> tuple[str, str]:
    """(TOML text, origin) of a built-in name or a file path, checked: a file, at most
    MAX_FILE_BYTES, UTF-8."""
    text_source = str(source)
    if text_source in builtin_names():
        return builtin_text(text_source), f"built-in {text_source}"
    path = Path(source)
    if path.is_dir():
        raise ScenarioError(f"{text_source}: is a folder; expected a scenario .toml file or a built-in name "
                            f"({', '.join(builtin_names())})")
    if not path.is_file():
        raise ScenarioError(
            f"{text_source}: no such file, and not a built-in scenario "
            f"(expected one of: {', '.join(builtin_names())}, or a path to a .toml file)"
        )
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ScenarioError(f"{path}: {size / 1e6:.1f} MB; expected a scenario file of at most "
                                f"{MAX_FILE_BYTES // (1024 * 1024)} MB")
        raw = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read: {exc.strerror or exc}") from None
    return _decode(raw, str(path)), str(path)


def load_scenario(source: str | Path) -> Scenario:
    """A built-in scenario by name (``"case1"``) or a TOML file by path."""
    return loads_scenario(*read_scenario_text(source))


def scenario_to_toml(scenario: Scenario) -> str:
    """The scenario as TOML with every default filled in (what was run)."""
    data = scenario.model_dump(mode="json", exclude_none=True)
    return tomli_w.dumps(data)
