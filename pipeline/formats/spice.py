"""SPICE kernels of the rover and of a command sheet (SPEC §9), written and read with spiceypy.

The rover's frames kernel (FK) maps the kinematic tree (SPEC §3) onto SPICE:

* ``<P>_ROVER`` is a CK frame (class 3): the rover body; a sheet's CK gives its
  attitude relative to the site frame.
* a fixed frame (no joint, or the deploy joint at ``fixed_deg``) is a TK frame
  (class 4) relative to its parent; its matrix is the rotation of ``T_fixed``.
* a commandable joint frame (yaw, pitch) is two frames: a TK frame
  ``<NAME>_ZERO`` relative to the parent, holding the survey misalignment
  (``rpy_deg``) and the joint's ``zero_offset_deg``, and the CK frame ``<NAME>``
  whose CK reference frame is ``<NAME>_ZERO``; its CK holds only the rotation
  about the joint axis by the commanded angle.
* every frame origin is an ephemeris object (body ID = frame ID, name = frame
  name); a sheet's SPK gives its constant offset (``xyz_m``) from its parent's
  origin in the parent frame, so the lever arms of the cameras are data.

Names keep the NAIF rules: ``FRAME_<name>`` is a kernel-pool variable, so frame
names are at most 26 characters (variables <= 32); every kernel line is at most
132 characters.  Frame IDs are ``frame_base_id - 10 (i + 1)`` for the i-th
frame of the config (zero frames one less), the rover frame ``frame_base_id``,
the site frame ``frame_base_id - 900``; all configurable (:class:`SpiceNaming`).

Time: a sheet has no uplink time, so its commands are placed on a stated
timeline: command k holds from ``et0 + k step_s`` for ``hold_s`` seconds, with
``et0`` the plan's epoch in UTC converted to TDB through the leapseconds kernel
shipped here (NAIF's generic ``naif0012.tls``, written next to the kernels): an
epoch given by the caller, else the station's ``start_utc`` when it is a UTC
time, else the sheet's ``created_utc`` (the index JSON names the source).  The
SCLK counts TDB seconds past J2000 in 1/65536 s ticks.  The epochs of every
command are in the kernel index JSON.

The meta-kernel names its kernels as ``$KERNELS/<file>`` with ``PATH_VALUES =
( '.' )``: the folder travels (copy it anywhere; SPICE resolves the relative
path against the current directory, so furnsh it from the folder, set
PATH_VALUES to the folder's path, or use :func:`furnished_meta`).

SPICE lengths are kilometres; everything at this module's API is in metres.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import spiceypy as sp
from scipy.spatial.transform import Rotation
from spiceypy.utils.exceptions import SpiceyError

from pipeline import __version__
from pipeline.errors import BadInput, MastaimError
from pipeline.files.atomic import atomic_path, atomic_write_text
from pipeline.geometry.frames import T_site_rover_from_pose, invert_T
from pipeline.rover.config import ROOT_FRAME

KM_PER_M = 1e-3
MAX_FRAME_NAME = 26  # FRAME_<name> is a kernel-pool variable name: <= 32 characters
MAX_BODY_NAME = 36
MAX_LINE = 132
TICKS_PER_S = 65536
SITE = "site"
INDEX_SCHEMA = "mastaim.spice_kernels/1"
_NAME_RE = re.compile(r"^[A-Z][A-Z0-9_]*$")


@dataclass(frozen=True)
class SpiceNaming:
    """Names and NAIF IDs chosen by the user.

    ``prefix``: name prefix (default: the rover name's first word, upper case);
    ``naif_id``: the rover's (spacecraft) NAIF ID, negative; it is also the SCLK
    and the owner of the CK and SPK; ``frame_base_id``: the rover frame's ID
    (default ``naif_id * 1000``); ``names``: overrides, tree frame (``rover``,
    ``site`` or a config frame) -> SPICE frame name.
    """

    prefix: str | None = None
    naif_id: int = -999
    frame_base_id: int | None = None
    names: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class SpiceFrame:
    """One SPICE frame: name, ID, CK- or TK-based, its RELATIVE (TK) or CK reference frame name."""

    name: str
    frame_id: int
    tree_frame: str  # the rover-tree frame it belongs to ("rover", "site", config frames)
    ck: bool
    relative: str | None
    body_id: int  # ephemeris object at its origin
    matrix: np.ndarray | None = None  # TK: R_relative_frame (maps this frame to RELATIVE)


@dataclass
class RoverSpice:
    """The rover tree on SPICE names and IDs (validated against the NAIF rules)."""

    model: object
    naif_id: int
    prefix: str
    frames: dict[str, SpiceFrame]  # tree frame -> frame; zero frames under "<frame>:zero"

    def name(self, tree_frame: str) -> str:
        return self.frames[tree_frame].name

    def body(self, tree_frame: str) -> int:
        return self.frames[tree_frame].body_id

    @property
    def body_name(self) -> str:
        return self.prefix

    def joint_frames(self) -> list[str]:
        return [f for f in self.model.frame_names[1:] if _movable(self.model, f)]


def _movable(model, frame: str) -> bool:
    j = model.config.frames[frame].joint
    return j is not None and j.name is not None


def _default_prefix(rover_name: str) -> str:
    word = re.split(r"[-_ .]", rover_name.strip())[0].upper()
    word = re.sub(r"[^A-Z0-9_]", "", word)
    return word if word and word[0].isalpha() else f"R{word}"


def _default_name(prefix: str, frame: str) -> str:
    return f"{prefix}_{frame.upper().replace('OPTICAL', 'OPT')}"


def rover_spice(model, naming: SpiceNaming | None = None) -> RoverSpice:
    """Names and IDs of every frame of ``model``; BadInput when a NAIF rule would break."""
    n = naming or SpiceNaming()
    if not isinstance(n.naif_id, int) or n.naif_id >= 0:
        raise BadInput(f"{n.naif_id!r} is not a negative integer (a spacecraft NAIF ID)", field="naif_id")
    base = n.frame_base_id if n.frame_base_id is not None else n.naif_id * 1000
    prefix = (n.prefix or _default_prefix(model.name)).upper()
    unknown = set(n.names) - set(model.frame_names) - {SITE}
    if unknown:
        raise BadInput(f"no frame {sorted(unknown)} in rover {model.name!r} (frames: {', '.join(model.frame_names)}, site)",
                       field="names")
    tree = model.frame_names[1:]
    if len(tree) >= 89:
        raise BadInput(f"{len(tree)} frames do not fit the ID scheme (at most 88)", field="frames")

    def nm(tree_frame: str, suffix: str = "") -> str:
        own = n.names.get(tree_frame)
        return (own.upper() + suffix) if own else _default_name(prefix, tree_frame) + suffix

    frames: dict[str, SpiceFrame] = {
        ROOT_FRAME: SpiceFrame(nm(ROOT_FRAME), base, ROOT_FRAME, True, None, n.naif_id),
        SITE: SpiceFrame(nm(SITE), base - 900, SITE, False, None, base - 900, np.eye(3)),
    }
    for i, f in enumerate(tree):
        fid = base - 10 * (i + 1)
        parent = model.config.frames[f].parent
        R = model.T_fixed(f)[:3, :3]
        if _movable(model, f):
            zero = SpiceFrame(nm(f, "_ZERO"), fid - 1, f, False, frames[parent].name, fid, R)
            frames[f"{f}:zero"] = zero
            frames[f] = SpiceFrame(nm(f), fid, f, True, zero.name, fid)
        else:
            frames[f] = SpiceFrame(nm(f), fid, f, False, frames[parent].name, fid, R)
    seen_names: dict[str, str] = {}
    seen_ids: dict[int, str] = {}
    for key, fr in frames.items():
        if not _NAME_RE.match(fr.name) or len(fr.name) > MAX_FRAME_NAME:
            raise BadInput(f"SPICE frame name {fr.name!r} for {key!r} breaks the NAIF rules: expected A-Z, 0-9, _ and "
                           f"at most {MAX_FRAME_NAME} characters (FRAME_<name> <= 32); shorten the prefix or name it",
                           field=f"names.{fr.tree_frame}")
        if fr.name in seen_names:
            raise BadInput(f"SPICE frame name {fr.name!r} used for both {seen_names[fr.name]!r} and {key!r}",
                           field=f"names.{fr.tree_frame}")
        if fr.frame_id in seen_ids:
            raise BadInput(f"frame ID {fr.frame_id} used for both {seen_ids[fr.frame_id]!r} and {key!r}", field="frame_base_id")
        seen_names[fr.name] = key
        seen_ids[fr.frame_id] = key
    if len(prefix) > MAX_BODY_NAME or not _NAME_RE.match(prefix):
        raise BadInput(f"prefix {prefix!r} is not a NAIF body name (A-Z, 0-9, _, <= {MAX_BODY_NAME})", field="prefix")
    return RoverSpice(model, n.naif_id, prefix, frames)


# ---------------------------------------------------------------- text kernels
def _num(v: float) -> str:
    return f"{float(v):.17E}"


def _assign(var: str, value, raw: bool = False) -> list[str]:
    """``var = value`` lines (strings quoted unless ``raw``); a 3x3 matrix is listed column by column."""
    if isinstance(value, np.ndarray):
        cols = value.T.ravel()
        first = f"   {var:<28} = ( "
        pad = " " * len(first)
        rows = ["  ".join(_num(c) for c in cols[k:k + 3]) for k in range(0, 9, 3)]
        return [first + rows[0], pad + rows[1], pad + rows[2] + " )"]
    if isinstance(value, str) and not raw:
        value = f"'{value}'"
    return [f"   {var:<28} = {value}"]


def _frame_block(fr: SpiceFrame, naif_id: int) -> list[str]:
    i = fr.frame_id
    out = [*_assign(f"FRAME_{fr.name}", i), *_assign(f"FRAME_{i}_NAME", fr.name),
           *_assign(f"FRAME_{i}_CLASS", 3 if fr.ck else 4), *_assign(f"FRAME_{i}_CLASS_ID", i),
           *_assign(f"FRAME_{i}_CENTER", fr.body_id)]
    if fr.ck:
        out += [*_assign(f"CK_{i}_SCLK", naif_id), *_assign(f"CK_{i}_SPK", naif_id)]
    else:
        out += [*_assign(f"TKFRAME_{i}_RELATIVE", fr.relative), *_assign(f"TKFRAME_{i}_SPEC", "MATRIX"),
                *_assign(f"TKFRAME_{i}_MATRIX", fr.matrix)]
    return out


def _bodies_block(pairs: list[tuple[str, int]]) -> list[str]:
    out = []
    for name, code in pairs:
        out += [f"   NAIF_BODY_NAME += ( '{name}' )", f"   NAIF_BODY_CODE += ( {code} )"]
    return out


def _check_lines(text: str, what: str) -> str:
    for k, line in enumerate(text.splitlines(), 1):
        if len(line) > MAX_LINE:
            raise MastaimError(f"{what}: line {k} has {len(line)} characters (SPICE text kernels allow {MAX_LINE})")
    return text


def _wrap(text: str, width: int = 76) -> list[str]:
    import textwrap

    return [("   " + ln) if ln else "" for para in text.split("\n") for ln in (textwrap.wrap(para, width) or [""])]


def fk_kernel(model, naming: SpiceNaming | None = None) -> str:
    """Frames-kernel text of the rover (see the module docstring); loads with ``spiceypy.furnsh``."""
    rs = rover_spice(model, naming)
    src = model.path.name if getattr(model, "path", None) else "memory"
    sha = (getattr(model, "sha256", None) or "")[:16]
    out = ["KPL/FK", "", f"   Frames kernel of rover '{model.name}', written by mastaim {__version__}",
           f"   from {src} (sha256 {sha}...).", ""]
    out += _wrap(
        "Rover frame (rover): X up (normal to the base plate), Y right, Z forward.  Camera optical frames: z along "
        "the optical axis, x toward increasing image column, y toward increasing row.  TKFRAME matrices map vectors "
        "from the defined frame to its RELATIVE frame and are listed column by column.  A commandable joint frame "
        "is a TK frame <NAME>_ZERO (survey misalignment and zero offset) and a CK frame <NAME> whose CK reference "
        "frame is <NAME>_ZERO and whose C-kernel holds the rotation about the joint axis by the commanded angle.  "
        f"The rover frame {rs.name(ROOT_FRAME)} is CK-based too: a sheet's C-kernel gives its attitude in the site "
        "frame.  Frame origins are the bodies named like the frames; their offsets (the lever arms) are in the "
        "sheet's SPK (mastaim spice SHEET --out DIR).")
    out += ["", f"   {'SPICE frame':<26} {'ID':>8}  class  {'relative / CK reference':<26} tree frame"]
    for key, fr in rs.frames.items():
        if key == SITE:
            continue
        rel = fr.relative or "(site frame, from the sheet)"
        out.append(f"   {fr.name:<26} {fr.frame_id:>8}  {'CK' if fr.ck else 'TK':<5}  {rel:<26} {key}")
    out.append("")
    for f in model.frame_names[1:]:
        spec = model.config.frames[f]
        t = model.T_fixed(f)[:3, 3]
        j = spec.joint
        js = ""
        if j is not None and j.name is not None:
            js = (f"; joint {j.name}: axis {list(j.axis)}, limits {list(j.limits_deg)} deg, "
                  f"zero offset {j.zero_offset_deg} deg")
        elif j is not None:
            js = f"; fixed joint at {j.fixed_deg} deg about {list(j.axis)}"
        out += _wrap(f"{rs.name(f)}: origin at ({t[0]:.6f}, {t[1]:.6f}, {t[2]:.6f}) m in "
                     f"{rs.frames[spec.parent].name}; rpy {list(spec.rpy_deg)} deg{js}.")
    out += ["", "\\begindata", ""]
    for key, fr in rs.frames.items():
        if key != SITE:
            out += [*_frame_block(fr, rs.naif_id), ""]
    out += _bodies_block([(rs.body_name, rs.naif_id)] + [(rs.name(f), rs.body(f)) for f in model.frame_names[1:]])
    out += ["", "\\begintext", ""]
    return _check_lines("\n".join(out), "FK")


def site_fk_kernel(rs: RoverSpice, relative: str = "J2000") -> str:
    """Frames kernel of the site frame (NED) of a sheet, and the body at its origin.

    mastaim does not know where the site lies on Mars, so the site frame is tied
    to ``relative`` by an identity placeholder: geometry in the site and rover
    frames does not depend on it; replace the matrix (and add an SPK of the
    site origin) for planetary geometry.
    """
    fr = rs.frames[SITE]
    fr = SpiceFrame(fr.name, fr.frame_id, SITE, False, relative, fr.body_id, np.eye(3))
    out = ["KPL/FK", ""]
    out += _wrap(f"Site frame of a mastaim command sheet: X north, Y east, Z down (NED), origin the site's chosen "
                 f"surface point (body {fr.name}).  PLACEHOLDER: tied to {relative} by the identity; mastaim does "
                 "not know the site's location on Mars.  Rover and site geometry does not depend on it.")
    out += ["", "\\begindata", "", *_frame_block(fr, rs.naif_id), "", *_bodies_block([(fr.name, fr.body_id)]),
            "", "\\begintext", ""]
    return _check_lines("\n".join(out), "site FK")


def sclk_kernel(naif_id: int) -> str:
    """A one-partition type-1 SCLK: TDB seconds past J2000 in ticks of 1/65536 s."""
    k = -naif_id
    end = float(2**32 * TICKS_PER_S)
    out = ["KPL/SCLK", ""]
    out += _wrap(f"Spacecraft clock of NAIF ID {naif_id} written by mastaim: counts TDB seconds past J2000 "
                 f"(coefficients 0 ticks <-> 0 s TDB, 1 s per count), two fields 'seconds:1/{TICKS_PER_S}'.")
    out += ["", "\\begindata", "",
            *_assign("SCLK_KERNEL_ID", "( @2000-01-01/12:00:00 )", raw=True),
            *_assign(f"SCLK_DATA_TYPE_{k}", "( 1 )", raw=True),
            *_assign(f"SCLK01_TIME_SYSTEM_{k}", "( 1 )", raw=True),
            *_assign(f"SCLK01_N_FIELDS_{k}", "( 2 )", raw=True),
            *_assign(f"SCLK01_MODULI_{k}", f"( 4294967296 {TICKS_PER_S} )", raw=True),
            *_assign(f"SCLK01_OFFSETS_{k}", "( 0 0 )", raw=True),
            *_assign(f"SCLK01_OUTPUT_DELIM_{k}", "( 1 )", raw=True),
            *_assign(f"SCLK_PARTITION_START_{k}", "( 0.0 )", raw=True),
            *_assign(f"SCLK_PARTITION_END_{k}", f"( {_num(end)} )", raw=True),
            *_assign(f"SCLK01_COEFFICIENTS_{k}", "( 0.0  0.0  1.0 )", raw=True),
            "", "\\begintext", ""]
    return _check_lines("\n".join(out), "SCLK")


#: NAIF's generic leapseconds kernel (public text), shipped as package data.
LSK = Path(__file__).parent / "data" / "naif0012.tls"
MK_SYMBOL = "KERNELS"


def meta_kernel(paths: list[Path]) -> str:
    """A meta-kernel loading ``paths`` (files of one folder) as ``$KERNELS/<name>``, ``KERNELS`` = ``.``: relative
    to the current directory, so the folder can be copied (kernel-pool strings hold 80 characters, so longer
    names are continued with '+')."""
    if len({Path(p).resolve().parent for p in paths}) > 1:
        raise ValueError("the kernels of a meta-kernel must share one folder")
    out = ["KPL/MK", ""]
    out += _wrap("mastaim: the kernels of one command sheet, named relative to this folder.  SPICE resolves "
                 "PATH_VALUES against the current directory: furnsh this file from its folder, or replace '.' "
                 "below by the folder's path (absolute, or relative to where you load it).")
    out += ["", "\\begindata", "", "   PATH_VALUES  = ( '.' )", f"   PATH_SYMBOLS = ( '{MK_SYMBOL}' )", "",
            "   KERNELS_TO_LOAD = ("]
    for p in paths:
        s = f"${MK_SYMBOL}/{Path(p).name}"
        chunks = [s[i:i + 72] for i in range(0, len(s), 72)]
        for c in chunks[:-1]:
            out.append(f"      '{c}+'")
        out.append(f"      '{chunks[-1]}'")
    out += ["   )", "", "\\begintext", ""]
    return _check_lines("\n".join(out), "meta-kernel")


def meta_kernel_paths(meta: str | Path) -> list[Path]:
    """The kernels a meta-kernel written by :func:`meta_kernel` loads, resolved against its own folder."""
    meta = Path(meta)
    body = "".join(re.findall(r"\\begindata(.*?)(?:\\begintext|$)", meta.read_text(), re.DOTALL))
    m = re.search(r"KERNELS_TO_LOAD\s*=\s*\((.*?)\)", body, re.DOTALL)
    if m is None:
        raise BadInput("no KERNELS_TO_LOAD in the meta-kernel", file=str(meta))
    names = "".join(s[:-1] if s.endswith("+") else s + "\n" for s in re.findall(r"'([^']*)'", m.group(1))).split()
    return [meta.parent / n.replace(f"${MK_SYMBOL}/", "", 1) for n in names]


# ----------------------------------------------------------- kernel pool
@contextlib.contextmanager
def furnished(paths):
    """Load kernels for the duration of the block, then unload exactly those."""
    loaded = []
    try:
        for p in paths:
            sp.furnsh(str(p))
            loaded.append(str(p))
        yield
    except SpiceyError as exc:
        raise MastaimError(f"SPICE: {_short(exc)}") from None
    finally:
        for p in reversed(loaded):
            with contextlib.suppress(SpiceyError):
                sp.unload(p)


def furnished_meta(meta: str | Path):
    """Load the kernels of a mastaim meta-kernel from wherever its folder now is (see :func:`furnished`)."""
    return furnished(meta_kernel_paths(meta))


def _short(exc: SpiceyError) -> str:
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip() and not ln.startswith("=")]
    return " ".join(ln for ln in lines if not ln.startswith("Toolkit version"))[:400]


# ------------------------------------------------------- sheet kernels
@dataclass(frozen=True)
class CommandEpoch:
    """Where command k sits on the kernels' timeline (TDB seconds past J2000)."""

    target_id: str
    yaw_deg: float
    pitch_deg: float
    start_et_s: float
    stop_et_s: float

    @property
    def et_s(self) -> float:
        """A representative epoch inside the hold interval."""
        return 0.5 * (self.start_et_s + self.stop_et_s)

    @property
    def calendar_tdb(self) -> str:
        return sp.etcal(self.et_s)

    @property
    def utc(self) -> str:
        """The start of the hold in UTC (ISO, ms)."""
        with furnished([LSK]):
            return sp.et2utc(self.start_et_s, "ISOC", 3) + "Z"


@dataclass(frozen=True)
class PlanEpoch:
    """When the plan puts its first command: a UTC time, where it came from, and TDB seconds past J2000."""

    utc: str
    source: str
    et_s: float


def _utc_et(utc: str) -> float | None:
    """TDB seconds past J2000 of a UTC time (ISO or SPICE calendar, optional trailing Z); None if it is none."""
    text = str(utc).strip()
    text = text[:-1] if text.endswith("Z") else text
    if not re.match(r"^\d{4}-", text):  # "sol 41 10:30 LMST" and the like are not UTC
        return None
    with furnished([LSK]):
        try:
            return float(sp.str2et(text))
        except SpiceyError:
            return None


def _station_start_utc(sheet) -> str | None:
    """``start_utc`` of the station.yaml the sheet was planned from, if it is still that file (same sha256)."""
    from pipeline.files.strict_io import read_data

    for inp in sheet.inputs or []:
        if inp.role == "station:station.yaml" and inp.path:
            f = Path(inp.path)
            try:
                raw, sha = read_data(f)
                if sha == inp.sha256 and isinstance(raw, dict) and isinstance(raw.get("start_utc"), str):
                    return raw["start_utc"]
            except (OSError, BadInput):
                return None
    return None


def plan_epoch(sheet, epoch_utc: str | None = None) -> PlanEpoch:
    """The first command's epoch: ``epoch_utc`` if given, else the station's ``start_utc`` when it is a UTC time,
    else the sheet's ``created_utc``.  BadInput for an epoch that is not a UTC time or lies before J2000."""
    if epoch_utc is not None:
        cands = [(epoch_utc, "given epoch", "epoch")]
    else:
        st = _station_start_utc(sheet)
        cands = [(st, "station.yaml start_utc", None)] if st and _utc_et(st) is not None else []
        cands.append((sheet.created_utc, "sheet created_utc (the station gives no UTC start time)", "created_utc"))
    utc, source, field_ = cands[0]
    et0 = _utc_et(utc)
    if et0 is None:
        raise BadInput(f"{utc!r} is not a UTC time (expected e.g. 2026-03-01T10:30:00Z)", field=field_)
    if et0 < 0:
        raise BadInput(f"{utc!r} is before J2000 (the SCLK starts there)", field=field_)
    return PlanEpoch(str(utc), source, et0)


def command_epochs(sheet, step_s: float = 60.0, hold_s: float = 30.0,
                   epoch: PlanEpoch | None = None) -> list[CommandEpoch]:
    """Command k holds on ``[et0 + k step_s, et0 + k step_s + hold_s]``, et0 the plan's epoch (:func:`plan_epoch`)."""
    if not 0 < hold_s < step_s:
        raise BadInput(f"hold {hold_s} s / step {step_s} s: expected 0 < hold < step", field="hold_s")
    et0 = (epoch or plan_epoch(sheet)).et_s
    return [CommandEpoch(c.target_id, float(c.mast.yaw_deg), float(c.mast.pitch_deg),
                         et0 + k * step_s, et0 + k * step_s + hold_s) for k, c in enumerate(sheet.commands)]


def joint_rotation(model, frame: str, yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """R_zero_frame: the commanded rotation of a joint frame relative to its zero frame."""
    T = invert_T(model.T_fixed(frame)) @ model.T_parent_child(frame, yaw_deg=yaw_deg, pitch_deg=pitch_deg)
    return T[:3, :3]


def _c_matrix(R_ref_frame: np.ndarray) -> np.ndarray:
    """SPICE C-matrix (reference -> frame) from R_ref_frame (frame -> reference), re-orthonormalised."""
    u, _, vt = np.linalg.svd(np.asarray(R_ref_frame, float).T)
    return u @ vt


def sheet_pose_T(sheet) -> np.ndarray | None:
    """T_site_rover of the sheet's rover pose (None if the sheet has none)."""
    p = sheet.rover_pose
    if p is None:
        return None
    return T_site_rover_from_pose(p.position_ned_m, p.heading_deg, p.pitch_deg, p.roll_deg)


@dataclass
class KernelCheck:
    """Largest disagreement between the kernels and the project's FK over all commands and frames."""

    max_angle_deg: float
    max_position_m: float
    commands: int
    frames: list[str]
    site_checked: bool

    def as_dict(self) -> dict:
        return {"max_angle_deg": self.max_angle_deg, "max_position_m": self.max_position_m, "commands": self.commands,
                "frames": self.frames, "site_checked": self.site_checked}


@dataclass
class SheetKernels:
    """The files written for one sheet, the timeline and the self-check."""

    out_dir: Path
    fk: Path
    site_fk: Path | None
    sclk: Path
    ck: Path
    spk: Path
    meta: Path
    index: Path
    epochs: list[CommandEpoch]
    rover: RoverSpice
    check: KernelCheck
    lsk: Path | None = None

    @property
    def kernels(self) -> list[Path]:
        return [p for p in (self.lsk, self.fk, self.site_fk, self.sclk, self.ck, self.spk) if p is not None]


def _new_daf(path: Path, opener, ifname: str, comments: list[str]):
    path.unlink(missing_ok=True)
    h = opener(str(path), ifname[:60], 5000)
    sp.dafac(h, [c[:1000] for c in comments])
    return h


def _write_ck(path: Path, rs: RoverSpice, epochs: list[CommandEpoch], T_site_rover, comments):
    model = rs.model
    start = np.array([sp.sce2c(rs.naif_id, e.start_et_s) for e in epochs])
    stop = np.array([sp.sce2c(rs.naif_id, e.stop_et_s) for e in epochs])
    rates = np.full(len(epochs), 1.0 / TICKS_PER_S)
    h = _new_daf(path, sp.ckopn, f"mastaim CK {model.name}", comments)
    try:
        for f in rs.joint_frames():
            fr = rs.frames[f]
            quats = np.array([sp.m2q(_c_matrix(joint_rotation(model, f, e.yaw_deg, e.pitch_deg))) for e in epochs])
            sp.ckw02(h, float(start[0]), float(stop[-1]), fr.frame_id, fr.relative, f"{f} commanded"[:40],
                     len(epochs), start, stop, quats, np.zeros((len(epochs), 3)), rates)
        if T_site_rover is not None:
            fr = rs.frames[ROOT_FRAME]
            q = np.array([sp.m2q(_c_matrix(T_site_rover[:3, :3]))])
            sp.ckw02(h, float(start[0]), float(stop[-1]), fr.frame_id, rs.name(SITE), "rover attitude in site",
                     1, start[:1], stop[-1:], q, np.zeros((1, 3)), rates[:1])
    finally:
        sp.ckcls(h)


def _write_spk(path: Path, rs: RoverSpice, epochs: list[CommandEpoch], T_site_rover, comments):
    model = rs.model
    first, last = epochs[0].start_et_s, epochs[-1].stop_et_s
    h = _new_daf(path, sp.spkopn, f"mastaim SPK {model.name}", comments)

    def const(body, center, frame, xyz_m, segid):
        st = np.zeros((2, 6))
        st[:, :3] = np.asarray(xyz_m, float) * KM_PER_M
        sp.spkw08(h, body, center, frame, first, last, segid[:40], 1, 2, st, first, last - first)

    try:
        for f in model.frame_names[1:]:
            parent = model.config.frames[f].parent
            const(rs.body(f), rs.body(parent), rs.name(parent), model.T_fixed(f)[:3, 3], f"{f} origin in {parent}")
        if T_site_rover is not None:
            const(rs.naif_id, rs.body(SITE), rs.name(SITE), T_site_rover[:3, 3], "rover origin in site")
    finally:
        sp.spkcls(h)


def check_kernels(rs: RoverSpice, epochs: list[CommandEpoch], T_site_rover=None, frames=None) -> KernelCheck:
    """pxform/spkpos from the loaded kernels against ``T_rover`` (and T_site_rover . T_rover) at every command."""
    model = rs.model
    frames = list(frames or model.frame_names[1:])
    worst_a = worst_p = 0.0
    for e in epochs:
        for f in frames:
            T = model.T_rover(f, yaw_deg=e.yaw_deg, pitch_deg=e.pitch_deg)
            refs = [(ROOT_FRAME, rs.naif_id, T)]
            if T_site_rover is not None:
                refs.append((SITE, rs.body(SITE), T_site_rover @ T))
            for ref, obs, Tr in refs:
                M = np.asarray(sp.pxform(rs.name(ref), rs.name(f), e.et_s))  # ref -> f, i.e. R_f_ref
                ang = float(np.rad2deg(Rotation.from_matrix(M @ Tr[:3, :3]).magnitude()))
                pos, _ = sp.spkpos(str(rs.body(f)), e.et_s, rs.name(ref), "NONE", str(obs))
                d = float(np.linalg.norm(np.asarray(pos) / KM_PER_M - Tr[:3, 3]))
                worst_a, worst_p = max(worst_a, ang), max(worst_p, d)
    return KernelCheck(worst_a, worst_p, len(epochs), frames, T_site_rover is not None)


def _sha256(path: Path) -> str:
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def write_sheet_kernels(sheet, model, out_dir: str | Path, naming: SpiceNaming | None = None,
                        stem: str | None = None, step_s: float = 60.0, hold_s: float = 30.0,
                        sheet_path: str | Path | None = None, epoch_utc: str | None = None) -> SheetKernels:
    """LSK, FK, site FK, SCLK, CK (ckw02), SPK (type 8) and a meta-kernel for every command of ``sheet``.

    The first command is at ``epoch_utc`` (UTC), by default the station's planned start (:func:`plan_epoch`).

    The kernels are loaded back and checked against the model's FK for every
    frame at every command; a disagreement above 1e-9 deg / 1e-9 m is a bug (exit 1).
    """
    if not sheet.commands:
        raise BadInput("the sheet has no commands: no commanded mast state to write", field="commands")
    if sheet.rover.sha256 != model.sha256:
        raise BadInput(f"rover config {model.path} (sha256 {str(model.sha256)[:12]}) is not the one the sheet was "
                       f"planned with (sha256 {sheet.rover.sha256[:12]})", field="rover")
    rs = rover_spice(model, naming)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = stem or (f"{sheet.station}_" if sheet.station else "") + rs.prefix.lower()
    epoch = plan_epoch(sheet, epoch_utc)
    epochs = command_epochs(sheet, step_s, hold_s, epoch)
    T_sr = sheet_pose_T(sheet)
    comments = [f"mastaim {__version__} kernels of a command sheet ({sheet.schema_id})",
                f"station {sheet.station}, created {sheet.created_utc}, rover {model.name} sha256 {model.sha256}",
                f"{len(epochs)} commands; command k holds on [et0 + {step_s} k, + {hold_s}] s TDB, et0 = {epochs[0].start_et_s}"
                f" ({epoch.utc} UTC, {epoch.source})",
                "lengths in km (SPICE); see the index JSON for the epochs of each target"]
    lsk = atomic_write_text(out / LSK.name, LSK.read_text())
    fk = atomic_write_text(out / f"{stem}.tf", fk_kernel(model, naming))
    site_fk = atomic_write_text(out / f"{stem}_site.tf", site_fk_kernel(rs)) if T_sr is not None else None
    sclk = atomic_write_text(out / f"{stem}.tsc", sclk_kernel(rs.naif_id))
    texts = [p for p in (lsk, fk, site_fk, sclk) if p is not None]
    ck, spk = out / f"{stem}.bc", out / f"{stem}.bsp"
    with furnished(texts):
        with atomic_path(ck) as tmp:
            _write_ck(tmp, rs, epochs, T_sr, comments)
        with atomic_path(spk) as tmp:
            _write_spk(tmp, rs, epochs, T_sr, comments)
    kernels = [*texts, ck, spk]
    meta = atomic_write_text(out / f"{stem}.tm", meta_kernel(kernels))
    with furnished(kernels):
        check = check_kernels(rs, epochs, T_sr)
    if not (check.max_angle_deg <= 1e-9 and check.max_position_m <= 1e-9):
        raise MastaimError(f"SPICE kernels disagree with the rover FK by {check.max_angle_deg:.3g} deg / "
                           f"{check.max_position_m:.3g} m (bug)")
    index = {
        "schema": INDEX_SCHEMA,
        "sheet": {"path": str(sheet_path) if sheet_path else None, "station": sheet.station,
                  "created_utc": sheet.created_utc},
        "rover": {"name": model.name, "sha256": model.sha256, "naif_id": rs.naif_id, "body": rs.body_name},
        "kernels": {p.name: _sha256(p) for p in kernels},
        "meta_kernel": meta.name,
        "frames": {k: {"name": f.name, "id": f.frame_id, "class": "CK" if f.ck else "TK",
                       "relative": "J2000 (placeholder)" if k == SITE else f.relative, "body_id": f.body_id}
                   for k, f in rs.frames.items() if k != SITE or T_sr is not None},
        "timeline": {"et0_tdb_s": epochs[0].start_et_s, "epoch_utc": epoch.utc, "epoch_source": epoch.source,
                     "step_s": step_s, "hold_s": hold_s,
                     "note": f"et0 = the epoch (UTC) in TDB seconds past J2000 (leapseconds: {LSK.name}); "
                             "SCLK = TDB seconds past J2000"},
        "commands": [{"target_id": e.target_id, "yaw_deg": e.yaw_deg, "pitch_deg": e.pitch_deg,
                      "start_et_tdb_s": e.start_et_s, "stop_et_tdb_s": e.stop_et_s, "et_tdb_s": e.et_s,
                      "calendar_tdb": e.calendar_tdb, "utc": e.utc} for e in epochs],
        "check": check.as_dict(),
    }
    idx = atomic_write_text(out / f"{stem}.json", json.dumps(index, indent=2) + "\n")
    return SheetKernels(out, fk, site_fk, sclk, ck, spk, meta, idx, epochs, rs, check, lsk)
