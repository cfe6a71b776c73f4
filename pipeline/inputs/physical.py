"""Physical ranges of every number an input file gives, and the safe id pattern, in one place.

The rover config (SPEC §3), the station archive and the targets files (SPEC §8)
type their fields with these; files are validated in strict mode
(:mod:`pipeline.files.strict_io`: a boolean or a string is not a number, ``2048.0``
is not an integer), so a value outside its range, a non-finite one or one of
the wrong kind is exit 2 naming the file, the field and the value.

The ranges are generous (they bound what a real rover, station or target can
be, not what is typical), and they are the only place these limits live:

=====================  ===========================  =========================================
type                   range                        used for
=====================  ===========================  =========================================
``AngleDeg``           [-360, 360] deg              rpy_deg, joint limits/offsets, heading,
                                                    navcam yaw/pitch at capture
``TiltDeg``            [-90, 90] deg                rover pitch and roll
``PartM``              [-20, 20] m                  frame offsets xyz_m, camera centres c_m,
                                                    the rover body box (a rover is metres)
``SiteM``              [-1e6, 1e6] m                site-frame positions (position_ned_m,
                                                    site_ned_m: a site frame is local)
``TargetRoverM``       [-1e4, 1e4] m                targets in the rover frame
``RangeM``             [0, 1000] m                  allowed MSCam-target distances, min_range_m
``SigmaM``             [0, 100] m                   1-sigma position errors
``SigmaDeg``           [0, 180] deg                 1-sigma angle errors
``JointSigmaDeg``      [0, 10] deg                  1-sigma mast joint/control error of the aiming
                                                    error prediction (settings, ``--joint-sigma-deg``)
``FocalPx``            [1, 1e6] px                  fx_px, fy_px
``ImagePx``            1 .. 65536 px (integer)      width_px, height_px, window_px
``PrincipalPx``        [-1e5, 1e5] px               cx_px, cy_px (then inside the image)
``PixelPx``            [-0.5, 1e6] px               picked pixel coordinates (u, v, dom_px)
``JplPx``              [-1e7, 1e7] px               CAHVOR h_px, v_px components
``UnitComp``           [-1e3, 1e3]                  components of a unit vector (axis, a, o;
                                                    its norm is checked where it is used)
``DistortionCoef``     [-1e3, 1e3]                  k1 k2 p1 p2 k3, CAHVOR r, CAHVORE e
``ExposureMs``         (0, 1e6] ms                  navcam exposure
``WavelengthNm``       [10, 1e5] nm                 bands_nm (``Bands``: at most 64, each once)
``TemperatureDegc``    [-273.15, 200] degC          thermal model temperatures
``Windows``            1 .. 64 (integer)            ROI block rows/cols in windows
``WindowNumber``       1 .. 65536 (integer)         a window number
``Sol``                0 .. 100000 (integer)        sol number
``SolverTolPx``        (0, 1] px                    the mast solver's convergence tolerance
``Iterations``         1 .. 10000 (integer)         the mast solver's iteration caps
``Text``               at most 4000 characters      notes, descriptions
=====================  ===========================  =========================================

Every number a command sheet carries that comes from an input is bounded in its
schema (``pipeline/products/schemas/command_sheet.schema.json``) by the same
range as here, so input that passes validation always makes a sheet that passes
its schema (``tests/test_command_sheet.py`` checks every bounded field of the schema
against the type here).  A target's site coordinates in the sheet are a pose
(``SiteM``) plus a rover-frame offset (``TargetRoverM``): the schema's bound is their sum.

Ids of stations, navcam pairs and targets match :data:`ID_PATTERN` (letters,
digits, ``_ - .``, starting with a letter or digit, at most 64 characters), so
an id can never name a path outside the folder it is written into; names of
frames, cameras and joints match :data:`NAME_PATTERN`; a site frame's name is a :data:`Label`
(any printable text up to 64 characters, as PDS labels name them: ``SITE_FRAME 3``).
"""

from __future__ import annotations

from typing import Annotated

from pydantic import AfterValidator, Field, StringConstraints

ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$"
NAME_PATTERN = r"^[A-Za-z_][A-Za-z0-9_.-]{0,63}$"
TEXT_MAX_CHARS = 4000


def _float(lo: float, hi: float, *, lo_open: bool = False, unit: str = "") -> type:
    bound = {"gt": lo} if lo_open else {"ge": lo}
    return Annotated[float, Field(allow_inf_nan=False, le=hi, description=f"{lo}..{hi} {unit}".strip(), **bound)]


def _int(lo: int, hi: int) -> type:
    return Annotated[int, Field(ge=lo, le=hi)]


AngleDeg = _float(-360.0, 360.0, unit="deg")
TiltDeg = _float(-90.0, 90.0, unit="deg")
PartM = _float(-20.0, 20.0, unit="m")
SiteM = _float(-1e6, 1e6, unit="m")
TargetRoverM = _float(-1e4, 1e4, unit="m")
RangeM = _float(0.0, 1000.0, unit="m")
SigmaM = _float(0.0, 100.0, unit="m")
SigmaDeg = _float(0.0, 180.0, unit="deg")
JointSigmaDeg = _float(0.0, 10.0, unit="deg")
FocalPx = _float(1.0, 1e6, unit="px")
ImagePx = _int(1, 65536)
PrincipalPx = _float(-1e5, 1e5, unit="px")
PixelPx = _float(-0.5, 1e6, unit="px")
JplPx = _float(-1e7, 1e7, unit="px")
UnitComp = _float(-1e3, 1e3)
DistortionCoef = _float(-1e3, 1e3)
ExposureMs = _float(0.0, 1e6, lo_open=True, unit="ms")
WavelengthNm = _float(10.0, 1e5, unit="nm")
TemperatureDegc = _float(-273.15, 200.0, unit="degC")
PerDegc = _float(-1e3, 1e3)
Linearity = _float(0.0, 2.0)
Windows = _int(1, 64)
WindowNumber = _int(1, 65536)
Sol = _int(0, 100_000)
BitDepth = _int(1, 16)
SolverTolPx = _float(0.0, 1.0, lo_open=True, unit="px")
Iterations = _int(1, 10_000)

Id = Annotated[str, StringConstraints(pattern=ID_PATTERN)]
Name = Annotated[str, StringConstraints(pattern=NAME_PATTERN)]
Text = Annotated[str, StringConstraints(max_length=TEXT_MAX_CHARS)]
Label = Annotated[str, StringConstraints(min_length=1, max_length=64, pattern=r"^[^\x00-\x1f\x7f]+$")]
Stamp = Annotated[str, StringConstraints(max_length=64)]

Vec3Part = tuple[PartM, PartM, PartM]
Vec3Angle = tuple[AngleDeg, AngleDeg, AngleDeg]
Vec3Unit = tuple[UnitComp, UnitComp, UnitComp]


def _each_once(v: tuple) -> tuple:
    dup = sorted({x for x in v if v.count(x) > 1})
    if dup:
        raise ValueError(f"bands {dup} are given more than once")
    return v


#: A list of bands (nm): at most 64, each given once (as a command sheet states them)
Bands = Annotated[tuple[WavelengthNm, ...], Field(max_length=64), AfterValidator(_each_once)]


def bounds_of(t) -> tuple[float, float]:
    """(lowest, highest) value of a bounded type of this module (open bounds as their limit)."""
    lo = hi = None
    for m in t.__metadata__[0].metadata:
        lo = next((getattr(m, k) for k in ("ge", "gt") if getattr(m, k, None) is not None), lo)
        hi = next((getattr(m, k) for k in ("le", "lt") if getattr(m, k, None) is not None), hi)
    return lo, hi
