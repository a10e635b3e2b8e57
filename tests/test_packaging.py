"""Packaging from the checkout (fast): resources found with importlib.resources, the example
specs, and the one-line message when the ``studies`` extra is missing.  The installed wheel
itself is exercised by tests/test_wheel.py."""

from pathlib import Path

import pytest
from billiard_unfolding._resources import resource_dir
from billiard_unfolding.cli import main
from billiard_unfolding.fmu import build
from billiard_unfolding.studies import cli as studies_cli
from click.testing import CliRunner

ROOT = Path(__file__).resolve().parents[1]


def test_the_editable_install_finds_the_checkout_folders():
    from billiard_unfolding.repro import repro_dir

    assert build.source_dir() == ROOT / "fmu"
    assert repro_dir() == ROOT / "paper_repro"
    assert set(studies_cli.example_specs()) == {"sweep", "robustness"}


def test_a_missing_resource_package_is_a_clear_error(monkeypatch):
    with pytest.raises(FileNotFoundError, match=r"the things are not installed .*reinstall billiard-unfolding"):
        resource_dir("billiard_unfolding._no_such_folder", "the things")
    monkeypatch.setattr(build, "SOURCES_PACKAGE", "billiard_unfolding._no_such_sources")
    with pytest.raises(build.BuildError, match="the FMU C sources are not installed"):
        build.source_dir()


def test_examples_lists_each_spec_with_its_command():
    res = CliRunner().invoke(main, ["examples"])
    assert res.exit_code == 0, res.output
    assert "billiard-unfolding sweep --example sweep" in res.output
    assert "billiard-unfolding compare --example robustness" in res.output
    for path in studies_cli.example_specs().values():
        assert f"({path})" in res.output


def test_sweep_takes_a_spec_or_an_example_not_both():
    spec = str(studies_cli.example_specs()["sweep"])
    for args, message in ((["sweep"], "give SPEC.toml or --example NAME"),
                          (["sweep", spec, "--example", "sweep"], "not both"),
                          (["compare", spec, "--example", "sweep"], "not both"),
                          (["sweep", "--example", "nope"], "'nope' is not one of")):
        res = CliRunner().invoke(main, args)
        assert res.exit_code == 2 and message in res.output, (args, res.output)


@pytest.mark.parametrize("command", ["sweep", "compare"])
def test_a_missing_extra_is_named_in_one_line(monkeypatch, tmp_path, command):
    monkeypatch.setattr(studies_cli, "EXTRA_MODULES", ("pandas", "billiard_unfolding_no_such_module"))
    res = CliRunner().invoke(main, [command, "--example", "sweep", "--out", str(tmp_path)])
    assert res.exit_code == 1
    assert res.output.strip().splitlines() == [
        f"Error: `{command}` needs the studies extra (billiard_unfolding_no_such_module not installed): "
        "pip install 'billiard-unfolding[studies]'"]
    assert not any(tmp_path.iterdir())  # nothing ran
