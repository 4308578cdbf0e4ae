"""What the command-line tests share: a small scenario, a call of ``swarmpc`` in-process, the
check of a usage error (exit 2, one line, no traceback, nothing on stdout) and a fixture that
fails a test if a simulation starts."""

from __future__ import annotations

import pytest

from swarmpc.cli import main

BASE = ('name = "t"\nduration = 0.1\n[reference]\ntype = "line"\nstart = [0.0, 0.0, -1.0]\n'
        'velocity = [0.0, 0.0, 0.0]\n[[agents]]\nstart = [0.0, 0.0, 0.0]\n')


def scenario_file(tmp_path, text: str = BASE, name: str = "s.toml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def cli(capsys, *argv: str):
    rc = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


def assert_usage_error(rc, out, err, *needles):
    assert rc == 2
    assert "Traceback" not in err
    assert err.startswith("swarmpc: error: ") and err.count("\n") == 1, f"not one line: {err!r}"
    for needle in needles:
        assert needle in err, f"{needle!r} not in {err!r}"
    assert out == ""


def files_under(path):
    return sorted(p.relative_to(path) for p in path.rglob("*"))


@pytest.fixture()
def no_simulation(monkeypatch):
    """Fail the test if a simulation is constructed (the checks must come first)."""
    import swarmpc.simulation

    def refuse(*_a, **_k):
        raise AssertionError("a simulation was started")

    monkeypatch.setattr(swarmpc.simulation.Simulation, "__init__", refuse)
