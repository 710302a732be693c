"""Version 0.1's module paths still import, as the same module objects, with a DeprecationWarning (for one version)."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

import sdsef


@pytest.mark.parametrize("old", sorted(sdsef.MOVED))
def test_an_old_path_is_the_new_module_with_a_warning(old: str):
    new = importlib.import_module(sdsef.MOVED[old])
    sys.modules.pop(old, None)
    with pytest.warns(DeprecationWarning, match=f"{old} moved to {sdsef.MOVED[old]}"):
        module = importlib.import_module(old)
    assert module is new
    assert module.__name__ == sdsef.MOVED[old] and module.__spec__.name == sdsef.MOVED[old]  # the real spec kept


def test_every_old_path_names_a_module_that_exists_and_none_is_left_behind():
    for old, new in sdsef.MOVED.items():
        assert importlib.util.find_spec(new) is not None, new
        assert old != new


def test_the_old_forms_of_import_all_work_and_share_one_object(monkeypatch):
    from sdsef.model import io as new_io

    monkeypatch.delitem(sys.modules, "sdsef.io", raising=False)
    monkeypatch.delattr(sdsef, "io", raising=False)  # an earlier ``import sdsef.io`` sets it
    with pytest.warns(DeprecationWarning, match="sdsef.io moved to sdsef.model.io"):
        from sdsef import io
    assert io is new_io and sdsef.io is new_io
    # A monkeypatch through the old path reaches the code that imports the new one.
    monkeypatch.setattr(io, "read_info", lambda path: "patched")
    assert new_io.read_info("x") == "patched"


def test_the_warning_names_the_line_that_imports_the_old_path():
    code = "import warnings\nwarnings.simplefilter('always')\nimport sdsef.certificate\nfrom sdsef import rollouts\n"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    lines = [line for line in out.stderr.splitlines() if "DeprecationWarning" in line]
    assert [line.split(":")[:2] for line in lines] == [["<string>", "3"], ["<string>", "4"]], out.stderr


def test_a_name_that_never_existed_is_still_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'nothing_here'"):
        _ = sdsef.nothing_here
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("sdsef.nothing_here")
