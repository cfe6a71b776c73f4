"""What lets the README's guided day run as written on the small sample (tests/test_readme.py runs it):
``MASTAIM_SAMPLE`` picks the sample ``mastaim sample`` builds, and a station archive's own ``settings.yaml``
is the day's settings unless ``--settings`` is given (the mini stations carry the settings of their 512-px
navcams so)."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from pipeline.app.cli import app
from pipeline.app.day import make_request
from pipeline.errors import BadInput


def test_an_unknown_sample_is_bad_input_naming_the_variable(monkeypatch):
    monkeypatch.setenv("MASTAIM_SAMPLE", "tiny")
    r = CliRunner().invoke(app, ["sample"])
    assert r.exit_code == 2, r.output
    assert "MASTAIM_SAMPLE" in r.output and "'tiny'" in r.output and "mini" in r.output and "full" in r.output


def test_a_stations_own_settings_are_the_days_unless_settings_is_given(tmp_path):
    st = tmp_path / "S1"
    st.mkdir()
    assert make_request(st).settings.terrain.grid.cell_m == 0.02  # none carried: the defaults
    (st / "settings.yaml").write_text("terrain: {grid: {cell_m: 0.05}}\n")
    assert make_request(st).settings.terrain.grid.cell_m == 0.05
    given = tmp_path / "given.yaml"
    given.write_text("terrain: {grid: {cell_m: 0.04}}\n")
    assert make_request(st, settings_file=given).settings.terrain.grid.cell_m == 0.04  # --settings wins
    (st / "settings.yaml").write_text("terrain: {grid: {cell_mm: 0.05}}\n")
    with pytest.raises(BadInput) as e:
        make_request(st)
    assert e.value.file and e.value.file.endswith("settings.yaml") and "cell_mm" in str(e.value)


def test_the_archives_settings_rule_is_one_for_the_day_and_aim(tmp_path):
    """``settings_file_for`` (the day's request and ``aim --station`` both call it): --settings wins, else the
    archive's settings.yaml, else the defaults."""
    from pipeline.inputs.settings import settings_file_for

    st = tmp_path / "st"
    st.mkdir()
    given = tmp_path / "mine.yaml"
    assert settings_file_for(st, None) is None and settings_file_for(None, None) is None
    (st / "settings.yaml").write_text("errors: {joint_sigma_deg: 0.5}\n")
    assert settings_file_for(st, None) == st / "settings.yaml"
    assert settings_file_for(st, given) == given
