"""Entry points: another package's controller, plant, disturbance or trajectory joins the role's
registry at its first use (found through a dist-info on sys.path, as pip installs one); one that
fails to load is a one-line warning naming it, and the rest load."""

from __future__ import annotations

from pathlib import Path

import pytest
from pydantic import BaseModel

from harness.core import Registry


class ThingConfig(BaseModel):
    type: str = "builtin"


PLUGIN = '''
from pydantic import BaseModel

from harness.core import Entry


class ThingConfig(BaseModel):
    """A thing (its docstring is its description)."""

    type: str = "good"


GOOD = Entry("good", ThingConfig, lambda cfg: "built")
BUILTIN = Entry("builtin", ThingConfig, lambda cfg: "theirs")
NOT_AN_ENTRY = 3


def make():
    return Entry("made", ThingConfig, lambda cfg: "made")
'''


def dist(folder: Path, group: str, points: dict[str, str]) -> None:
    """A minimal installed distribution: what importlib.metadata reads in a sys.path folder."""
    info = folder / "sampi_plugin_test-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: sampi-plugin-test\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[{group}]\n" + "".join(f"{k} = {v}\n" for k, v in points.items()))


def test_entry_points_join_the_registry_and_a_broken_one_is_a_warning(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "plugin_mod.py").write_text(PLUGIN)
    dist(tmp_path, "sampi.test_things", {"good": "plugin_mod:GOOD", "made": "plugin_mod:make",
                                          "gone": "no_such_module:X", "odd": "plugin_mod:NOT_AN_ENTRY",
                                          "misnamed": "plugin_mod:GOOD", "builtin": "plugin_mod:BUILTIN"})  # fmt: skip
    monkeypatch.syspath_prepend(str(tmp_path))
    reg: Registry[str] = Registry("thing", group="sampi.test_things")
    reg.register("builtin", ThingConfig, lambda cfg: "ours")
    assert capsys.readouterr().err == ""  # nothing is loaded before the first use
    assert reg.names() == ("builtin", "good", "made")
    assert reg["good"].build(None) == "built" and reg["made"].build(None) == "made"
    assert reg["builtin"].build(None) == "ours"  # a plug-in never replaces an entry of the package
    assert reg.origin("good") == "plugin_mod:GOOD" and reg.origin("builtin") == ""
    assert reg["good"].description == "A thing (its docstring is its description)."
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 4, err  # gone, odd, misnamed, builtin: one line each, naming the entry point
    assert all(line.startswith("warning: sampi.test_things entry point ") for line in err)
    assert any("'gone' (no_such_module:X) not loaded: ModuleNotFoundError" in line for line in err)
    assert any("'misnamed'" in line and "named 'good'" in line for line in err)
    assert any("'builtin'" in line and "registered already" in line for line in err)
    reg.names()
    assert capsys.readouterr().err == ""  # loaded once
