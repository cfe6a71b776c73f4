"""Mast-control error from label records (``pipeline.tools.labels.mast_control``), on hand-computed records: the wrap at
+-180 deg, rms / max |e| / mean / std, the azimuth split by move direction (and its threshold), what is left
once that bias is removed, the strings apart, and the YAML the error model reads back."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import yaml

from pipeline.tools.labels import mast_control
from pipeline.tools.labels.mast_control import control_errors, load_sigma_deg, write_control_errors


@dataclass
class Rec:
    """The fields ``control_errors`` reads from a :class:`pipeline.formats.pds3.LabelRecord` (angles given in degrees)."""

    instrument_id: str
    sol: int
    az_initial: float
    az_requested: float
    az_measured: float
    el_requested: float
    el_measured: float

    @property
    def rsm_rad(self) -> dict[str, float]:
        return {k: float(np.deg2rad(v)) for k, v in (
            ("AZIMUTH-INITIAL", self.az_initial), ("AZIMUTH-REQUESTED", self.az_requested),
            ("AZIMUTH-MEASURED", self.az_measured), ("ELEVATION-REQUESTED", self.el_requested),
            ("ELEVATION-MEASURED", self.el_measured))}

    def angle_deg(self, name: str) -> float:
        return float(np.rad2deg(self.rsm_rad[name]))


def _records():
    """String A: azimuth errors +0.3 / +0.1 on two moves toward +azimuth, -0.2 on a move toward -azimuth, +0.05
    on a move of 0.04 deg (below the 0.05 threshold: neither direction), one across +-180 (requested 179.9,
    measured -179.7: +0.4, a move of +20 deg); elevation errors -0.1, -0.3, +0.2, 0.0, -0.2.
    String B: one record, azimuth error -0.5 (requested -179.8, measured 179.7) after a move from 170 across
    the wrap (+10.2, not -349.8), elevation +0.6."""
    return [
        Rec("NAV_LEFT_A", 12, 10.0, 40.0, 40.3, -20.0, -20.1),
        Rec("NAV_LEFT_A", 12, 40.0, 90.0, 90.1, -30.0, -30.3),
        Rec("NAV_LEFT_A", 13, 90.0, 60.0, 59.8, -25.0, -24.8),
        Rec("NAV_LEFT_A", 13, 60.0, 60.04, 60.09, -25.0, -25.0),
        Rec("NAV_LEFT_A", 14, 159.9, 179.9, -179.7, -10.0, -10.2),
        Rec("NAV_LEFT_B", 20, 170.0, -179.8, 179.7, 5.0, 5.6),
    ]


def test_control_errors_hand_computed():
    a, b = control_errors(_records())
    assert (a.instrument_id, b.instrument_id) == ("NAV_LEFT_A", "NAV_LEFT_B")
    e_az = np.array([0.3, 0.1, -0.2, 0.05, 0.4])
    e_el = np.array([-0.1, -0.3, 0.2, 0.0, -0.2])
    assert a.azimuth.n == 5 and a.sols == [12, 13, 14]
    assert a.azimuth.rms_deg == pytest.approx(np.sqrt(np.mean(e_az**2)), abs=1e-9)  # 0.2449: rms, not a sum
    assert a.azimuth.max_abs_deg == pytest.approx(0.4, abs=1e-9)  # across the wrap, not 359.6
    assert a.azimuth.mean_deg == pytest.approx(0.13, abs=1e-9)
    assert a.azimuth.std_deg == pytest.approx(e_az.std(), abs=1e-9)
    assert a.elevation.rms_deg == pytest.approx(np.sqrt(np.mean(e_el**2)), abs=1e-9)
    assert a.elevation.max_abs_deg == pytest.approx(0.3, abs=1e-9)  # |-0.3|: the largest magnitude, not the max
    assert a.elevation.mean_deg == pytest.approx(-0.08, abs=1e-9)
    # moves: +30, +50, -30, +0.04 (neither), +20 across the wrap (not -340)
    assert (a.n_positive, a.n_negative) == (3, 1)
    assert a.azimuth_moving_positive_mean_deg == pytest.approx((0.3 + 0.1 + 0.4) / 3, abs=1e-9)
    assert a.azimuth_moving_negative_mean_deg == pytest.approx(-0.2, abs=1e-9)
    # minus each direction's mean (and the undirected one's own): 0.0333, -0.1667, 0, 0, 0.1333
    rest = np.array([0.3 - 0.8 / 3, 0.1 - 0.8 / 3, 0.0, 0.0, 0.4 - 0.8 / 3])
    assert a.azimuth_after_direction_bias.rms_deg == pytest.approx(np.sqrt(np.mean(rest**2)), abs=1e-9)
    assert a.azimuth_after_direction_bias.max_abs_deg == pytest.approx(0.5 / 3, abs=1e-9)
    # string B alone: -0.5 across the wrap, its move +10.2 across the wrap: positive
    assert b.azimuth.n == 1 and b.azimuth.mean_deg == pytest.approx(-0.5, abs=1e-9)
    assert b.elevation.mean_deg == pytest.approx(0.6, abs=1e-9)
    assert (b.n_positive, b.n_negative) == (1, 0) and np.isnan(b.azimuth_moving_negative_mean_deg)
    assert b.azimuth_moving_positive_mean_deg == pytest.approx(-0.5, abs=1e-9)


def test_move_threshold_decides_the_direction():
    """A move of 0.04 deg counts as positive once the threshold is below it, and the 0.05 default keeps it out."""
    recs = _records()[:4]
    (a,) = control_errors(recs)
    assert (a.n_positive, a.n_negative) == (2, 1)
    (a,) = control_errors(recs, moved_deg=0.03)
    assert (a.n_positive, a.n_negative) == (3, 1)
    assert a.azimuth_moving_positive_mean_deg == pytest.approx((0.3 + 0.1 + 0.05) / 3, abs=1e-9)


def test_records_without_a_requested_azimuth_are_left_out():
    r = _records()[0]

    class NoRequest(Rec):
        @property
        def rsm_rad(self):
            d = super().rsm_rad
            del d["AZIMUTH-REQUESTED"]
            return d

    odd = NoRequest(**{k: getattr(r, k) for k in r.__dataclass_fields__})
    (a,) = control_errors([odd] + _records()[1:3])
    assert a.azimuth.n == 2


def test_written_file_reads_back_as_sigmas(tmp_path, monkeypatch):
    errs = control_errors(_records())
    out = write_control_errors(errs, tmp_path / "mc" / "two-strings.yaml", "6 hand-made records")
    doc = yaml.safe_load(out.read_text())
    a = doc["strings"]["NAV_LEFT_A"]
    assert a["sigma_deg"]["azimuth"] == pytest.approx(errs[0].azimuth.rms_deg)
    assert a["sigma_deg"]["elevation"] == pytest.approx(errs[0].elevation.rms_deg)
    assert a["bias_deg"]["azimuth_moving_positive"] == pytest.approx(0.8 / 3)
    assert a["bias_deg"]["elevation"] == pytest.approx(-0.08)
    assert a["random_sigma_deg"]["elevation"] == pytest.approx(errs[0].elevation.std_deg)
    assert doc["provenance"]["source"] == "6 hand-made records"
    monkeypatch.setattr(mast_control, "MAST_CONTROL_DIR", tmp_path / "mc")
    # the largest over strings per axis (B: 0.5 / 0.6), or one string's own
    assert load_sigma_deg("two-strings") == pytest.approx({"azimuth": 0.5, "elevation": 0.6})
    assert load_sigma_deg("two-strings", "NAV_LEFT_A") == pytest.approx(
        {"azimuth": errs[0].azimuth.rms_deg, "elevation": errs[0].elevation.rms_deg})
