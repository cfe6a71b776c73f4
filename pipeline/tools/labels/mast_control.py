"""Mast-control error measured from flight labels: requested vs measured joint angles.

Each MSL label carries the Remote Sensing Mast's AZIMUTH/ELEVATION REQUESTED
(commanded), MEASURED (encoders at the exposure), INITIAL and FINAL angles.
``measured - requested`` per axis is the control error a planner suffers when it
uplinks angles; summarised per camera string (rms, max, mean, and the azimuth
error split by the direction of the move, which shows as backlash).  Written as
a small YAML under ``configs/mast_control/`` for the error model as a measured
alternative to the paper's 0.2 deg (1 sigma) per axis.  Degrees throughout.
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import yaml

from pipeline.files.strict_io import read_data
from pipeline.formats.pds3 import LabelRecord

MAST_CONTROL_DIR = Path(__file__).resolve().parents[3] / "configs" / "mast_control"


def _wrap_deg(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a) + 180.0) % 360.0 - 180.0


@dataclass(frozen=True)
class AxisError:
    rms_deg: float
    max_abs_deg: float
    mean_deg: float
    std_deg: float
    n: int


@dataclass(frozen=True)
class StringControlError:
    instrument_id: str
    azimuth: AxisError
    elevation: AxisError
    azimuth_moving_positive_mean_deg: float  # mean error of moves toward +azimuth (requested > initial)
    azimuth_moving_negative_mean_deg: float
    n_positive: int
    n_negative: int
    azimuth_after_direction_bias: AxisError  # azimuth error minus its per-move-direction mean (backlash removed)
    sols: list[int]


def _axis(e: np.ndarray) -> AxisError:
    e = np.asarray(e, float)
    return AxisError(float(np.sqrt(np.mean(e * e))), float(np.max(np.abs(e))), float(e.mean()), float(e.std()), len(e))


def control_errors(recs: Sequence[LabelRecord], moved_deg: float = 0.05) -> list[StringControlError]:
    """Per camera string: measured - requested, per axis; azimuth split by move direction (moves > ``moved_deg``)."""
    out = []
    for inst in sorted({r.instrument_id for r in recs}):
        rs = [r for r in recs if r.instrument_id == inst and "AZIMUTH-REQUESTED" in r.rsm_rad]
        ang = lambda k: np.array([r.angle_deg(k) for r in rs])  # noqa: E731
        e_az = _wrap_deg(ang("AZIMUTH-MEASURED") - ang("AZIMUTH-REQUESTED"))
        e_el = _wrap_deg(ang("ELEVATION-MEASURED") - ang("ELEVATION-REQUESTED"))
        move = _wrap_deg(ang("AZIMUTH-REQUESTED") - ang("AZIMUTH-INITIAL"))
        pos, neg = move > moved_deg, move < -moved_deg
        mp = float(e_az[pos].mean()) if pos.any() else float("nan")
        mn = float(e_az[neg].mean()) if neg.any() else float("nan")
        rest = ~(pos | neg)
        e_dir = e_az - np.where(pos, mp, 0.0) - np.where(neg, mn, 0.0) - np.where(rest, e_az[rest].mean() if rest.any() else 0.0, 0.0)
        out.append(StringControlError(inst, _axis(e_az), _axis(e_el), mp, mn, int(pos.sum()), int(neg.sum()),
                                      _axis(e_dir), sorted({r.sol for r in rs})))
    return out


def write_control_errors(errs: Sequence[StringControlError], out: Path, source: str) -> Path:
    """The YAML the error model reads: per string and per axis sigma (= rms) in degrees, with provenance."""
    doc = {
        "name": "msl-rsm-navcam",
        "description": "Remote Sensing Mast control error, measured (encoders at exposure) minus requested angles, "
                       "from MSL Navcam flight labels; a measured alternative to the paper's 0.2 deg 1-sigma per axis.",
        "provenance": {
            "source": source,
            "data_set": "MSL-M-NAVCAM-2-EDR-V1.0 (Maki 2013)",
            "written_by": "pipeline.tools.labels.mast_control.write_control_errors",
            "date_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "definition": "error = wrap(ANGLE-MEASURED - ANGLE-REQUESTED), degrees. sigma_deg: the rms of the raw "
                          "error (what an uncalibrated planner sees); bias_deg: its systematic part (elevation mean, "
                          "azimuth mean per move direction); random_sigma_deg: what is left once the bias is modelled",
        },
        "strings": {e.instrument_id: {"sigma_deg": {"azimuth": e.azimuth.rms_deg, "elevation": e.elevation.rms_deg},
                                      "bias_deg": {"azimuth_moving_positive": e.azimuth_moving_positive_mean_deg,
                                                   "azimuth_moving_negative": e.azimuth_moving_negative_mean_deg,
                                                   "elevation": e.elevation.mean_deg},
                                      "random_sigma_deg": {"azimuth": e.azimuth_after_direction_bias.rms_deg,
                                                           "elevation": e.elevation.std_deg},
                                      "azimuth": asdict(e.azimuth), "elevation": asdict(e.elevation),
                                      "azimuth_by_move_direction_mean_deg": {
                                          "positive": e.azimuth_moving_positive_mean_deg, "n_positive": e.n_positive,
                                          "negative": e.azimuth_moving_negative_mean_deg, "n_negative": e.n_negative},
                                      "sols": e.sols} for e in errs},
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(yaml.safe_dump(doc, sort_keys=False, width=120))
    return out


def load_sigma_deg(name: str = "msl-rsm-navcam", string: str | None = None) -> dict[str, float]:
    """Per-axis sigma (deg) of a measured mast-control error file; the largest over strings unless ``string``."""
    doc = read_data(MAST_CONTROL_DIR / f"{name}.yaml")[0]
    st = doc["strings"]
    if string is not None:
        return dict(st[string]["sigma_deg"])
    return {ax: max(s["sigma_deg"][ax] for s in st.values()) for ax in ("azimuth", "elevation")}


def main(argv=None) -> int:
    """``python -m pipeline.tools.labels.mast_control LABEL_DIR --out configs/mast_control/msl-rsm-navcam.yaml``."""
    import argparse

    from pipeline.formats.pds3 import read_labels

    ap = argparse.ArgumentParser(description="measured-minus-requested mast angles from PDS3 labels")
    ap.add_argument("labels", type=Path)
    ap.add_argument("--out", type=Path, default=MAST_CONTROL_DIR / "msl-rsm-navcam.yaml")
    a = ap.parse_args(argv)
    recs = read_labels(a.labels)
    write_control_errors(control_errors(recs), a.out, f"{len(recs)} labels under {a.labels.name}/ (read with pipeline.formats.pds3)")
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
