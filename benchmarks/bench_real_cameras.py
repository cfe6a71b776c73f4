"""Real cameras: the Curiosity config fitted to flight labels, CAHVOR vs OpenCV, the mast-control error.

Run: ``python benchmarks/bench_real_cameras.py`` (reads ../shared/real; ~1-2 min).
Prints, per camera string and for the fit and held-back sols (split by sol):
camera centre rms, pointing rms, reprojection of points at 2-20 m from the
label's own CAHVOR into the shipped config's camera (string B with and
without its thermal model); the same chain driven by the REQUESTED angles
(shipped config, and refitted to them) as the baseline; the OpenCV fit
residual of one label CAHVOR per string; the requested-vs-measured table.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from pipeline.cameras.cahvor import to_opencv  # noqa: E402
from pipeline.formats.pds3 import read_label, read_labels  # noqa: E402
from pipeline.rover.fitting import fit  # noqa: E402
from pipeline.rover.model import RoverModel  # noqa: E402
from pipeline.tools.labels import fit as lf  # noqa: E402
from pipeline.tools.labels.mast_control import control_errors  # noqa: E402

#: the flight labels, in ``../shared`` beside the checkout (never copied into the repo, never a machine path)
LABELS = REPO.parent / "shared" / "real" / "msl_navcam"


def row(name, a: lf.PoseAgreement):
    print(f"  {name:<34} n={a.n:4d}  centre rms {a.centre_rms_m * 1e3:7.4f} mm (max {a.centre_max_m * 1e3:6.3f})"
          f"  pointing rms {a.pointing_rms_deg:8.5f} deg (max {a.pointing_max_deg:7.4f})"
          f"  reproj rms {a.reprojection_rms_px:6.3f} px (max {a.reprojection_max_px:6.3f})")


def main() -> int:
    if not LABELS.is_dir():
        print(f"bench_real_cameras: no flight labels at {LABELS} (../shared/real/msl_navcam beside the checkout)",
              file=sys.stderr)
        return 2
    t0 = time.time()
    recs = read_labels(LABELS)
    model = RoverModel.load("msl-curiosity")
    prov = model.config.provenance or {}
    val_sols = set(prov.get("validation_sols", []))
    print(f"{len(recs)} labels read in {time.time() - t0:.1f} s (cached pvl parse); config {model.path.name}, "
          f"held-back sols {sorted(val_sols)}")
    print("\nlabel CAHVOR vs config camera (driven by AZIMUTH/ELEVATION-MEASURED)")
    for inst in lf.STRINGS:
        rs = [r for r in recs if r.instrument_id == inst]
        for part, sel in (("fit", [r for r in rs if r.sol not in val_sols]), ("validation", [r for r in rs if r.sol in val_sols])):
            a = lf.agreement(model, sel)
            row(f"{inst} {part}", a)
            if inst.endswith("B"):
                b = lf.agreement(model, sel, thermal=False)
                row(f"{inst} {part}, no thermal model", b)
                print(f"  {'':<34} thermal model: reprojection x{b.reprojection_rms_px / a.reprojection_rms_px:.1f} better")
    right = [read_label(f) for f in sorted((LABELS.parent / "labels_more").glob("NR?_*.LBL"))]
    for r in (r for r in right if r.instrument_id in lf.RIGHT_STRINGS):
        row(f"{r.instrument_id} {r.product_id[:13]} (its label)", lf.agreement(model, [r]))
    checks = lf.check_labels(model, recs)
    worst = max(checks, key=lambda c: c.reprojection_rms_px)
    print(f"  labels far from the fitted chain (> {lf.FAR_FROM_CHAIN_PX:g} px rms): {sum(c.excluded for c in checks)} of "
          f"{len(checks)}; the largest {worst.reprojection_rms_px:.3f} px ({worst.product_id})")
    print("\nbaseline: the same chain driven by the REQUESTED angles")
    fit_r, val_r = lf.split_by_sol(recs)
    for inst in lf.STRINGS:
        sel = [r for r in val_r if r.instrument_id == inst]
        a = lf.agreement(model, sel, angles="REQUESTED")
        m = lf.agreement(model, sel)
        row(f"{inst} validation, shipped config", a)
        print(f"  {'':<34} pointing rms requested / measured = {a.pointing_rms_deg / m.pointing_rms_deg:.0f}x")
    t1 = time.time()
    res = fit(model, lf.msl_params(model), lf.pose_observations(fit_r, "REQUESTED"), lf.pose_observations(val_r, "REQUESTED"))
    m_req = RoverModel(res.config)
    print(f"  chain refitted to REQUESTED angles ({time.time() - t1:.0f} s; held {len(res.held)} unobservable):")
    for inst in lf.STRINGS:
        sel = [r for r in val_r if r.instrument_id == inst]
        row(f"{inst} validation, refit to requested", lf.agreement(m_req, sel, angles="REQUESTED"))
    print("\nOpenCV k1,k2,p1,p2 fit to one label CAHVOR per string (256x256, 24x24 grid)")
    for inst in lf.STRINGS:
        r = next(r for r in recs if r.instrument_id == inst and r.lines == 256)
        f, _ = to_opencv(lf.label_camera(r))
        print(f"  {inst} {r.product_id}: rms {f.rms_px:.4f} px, max {f.max_px:.4f} px, fx {f.camera.fx_px:.2f} px")
    print("\nmast control error: measured - requested (deg)")
    print(f"  {'string':<11}{'axis':<10}{'rms':>8}{'max':>8}{'mean':>9}{'std':>8}   azimuth mean by move direction (+ / -)")
    for e in control_errors(recs):
        for ax, s in (("azimuth", e.azimuth), ("elevation", e.elevation)):
            extra = (f"   {e.azimuth_moving_positive_mean_deg:+.3f} (n={e.n_positive}) / "
                     f"{e.azimuth_moving_negative_mean_deg:+.3f} (n={e.n_negative}); after: rms "
                     f"{e.azimuth_after_direction_bias.rms_deg:.3f}") if ax == "azimuth" else ""
            print(f"  {e.instrument_id:<11}{ax:<10}{s.rms_deg:8.3f}{s.max_abs_deg:8.3f}{s.mean_deg:+9.3f}{s.std_deg:8.3f}{extra}")
    print(f"  paper's assumption: 0.200 deg (1 sigma) per axis")
    print(f"\ntotal {time.time() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
