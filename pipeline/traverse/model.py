"""The traverse record (``DIR/traverse.json``): stations, site frames and their links, edges, targets.

Every pose is ``T_<frame>_rover`` (4x4, m) with a 6x6 covariance in the order of
:data:`pipeline.traverse.uncertain.COV_ORDER` ([rotation (rad), translation (m)], a left perturbation in the
frame's axes).  Site frames are kept as flight teams keep them (MSL's site index): the traverse's first frame
is the one the first station's telemetry names; a station may open a new frame whose origin is at that
rover with the axes of its parent (north, east, down), recorded as a link ``T_parent_child`` with its
covariance.  Coordinates move between frames only through :meth:`Traverse.transform_between`.
"""

from __future__ import annotations

from collections import deque
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from pipeline.errors import BadInput
from pipeline.files.atomic import atomic_write_text
from pipeline.files.strict_io import load_model

from .uncertain import compose, invert, transform_point

TRAVERSE_SCHEMA = "mastaim.traverse/1"
TRAVERSE_FILE = "traverse.json"

Name = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.:-]+$")]
Matrix = list[list[float]]


def _square(v: Matrix, n: int, what: str, psd: bool = True) -> Matrix:
    a = np.asarray(v, float)
    if a.shape != (n, n) or not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be a finite {n}x{n} matrix, got shape {a.shape}")
    if psd:
        if not np.allclose(a, a.T, atol=1e-12 + 1e-9 * np.abs(a).max()):
            raise ValueError(f"{what} must be symmetric")
        if np.linalg.eigvalsh(a).min() < -1e-9 * max(1.0, np.abs(a).max()):
            raise ValueError(f"{what} must be positive semi-definite")
    return v


def _rigid(v: Matrix) -> Matrix:
    a = np.asarray(_square(v, 4, "a pose", psd=False), float)
    R = a[:3, :3]
    if not (np.allclose(R.T @ R, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0 and np.allclose(a[3], [0, 0, 0, 1])):
        raise ValueError("a pose must be a rigid 4x4 transform (rotation, translation, last row 0 0 0 1)")
    return v


class _T(BaseModel):
    model_config = ConfigDict(extra="forbid")


class UncertainPose(_T):
    """``T_frame_x`` (4x4; m) and its 6x6 covariance ([rad, m], left perturbation in ``frame``'s axes)."""

    frame: Name
    T: Matrix
    cov6: Matrix

    _T_ok = field_validator("T")(classmethod(lambda cls, v: _rigid(v)))
    _C_ok = field_validator("cov6")(classmethod(lambda cls, v: _square(v, 6, "cov6")))

    @classmethod
    def of(cls, frame: str, T: np.ndarray, cov6: np.ndarray) -> UncertainPose:
        c = np.asarray(cov6, float)
        return cls(frame=frame, T=np.asarray(T, float).tolist(), cov6=(0.5 * (c + c.T)).tolist())

    @property
    def matrix(self) -> np.ndarray:
        return np.array(self.T, float)

    @property
    def cov(self) -> np.ndarray:
        return np.array(self.cov6, float)


class SiteFrame(_T):
    """A named site frame.  ``index`` counts as MSL's site index; ``origin_station`` is the station whose rover
    origin it starts at (None: the traverse's first frame, as its first station's telemetry names it)."""

    name: Name
    index: int = Field(ge=1)
    parent: Name | None = None
    origin_station: Name | None = None


class FrameLink(_T):
    """``T_parent_child`` between two site frames with its covariance (``frame`` = the parent)."""

    parent: Name
    child: Name
    pose: UncertainPose


class StationRecord(_T):
    """One station of the chain: its workspace, the frame it lives in, its telemetry and its solved pose."""

    id: Name
    workspace: Path
    station: Path  # the station archive
    frame: Name  # the site frame its pose (and its targets) are stated in
    opens_frame: bool = False  # this station declared ``frame`` (origin at its rover)
    telemetry: UncertainPose  # in the frame its station.yaml names (the traverse's first frame)
    pose: UncertainPose | None = None  # solved by the pose graph, in ``frame``
    source: str = "telemetry"  # what the pose rests on ("graph: ...", "telemetry")


class Edge(_T):
    """A measured relative pose ``T_from_to`` (the ``to`` rover in the ``from`` rover frame) with its covariance
    in the ``from`` rover's axes (``pose.frame`` = ``rover:<from>``)."""

    kind: Literal["odometry", "registration"]
    from_station: Name
    to_station: Name
    pose: UncertainPose
    detail: dict = {}


class CataloguedTarget(_T):
    """A target as catalogued at a station: a point in a named site frame (m) with its 3x3 covariance (m^2)."""

    id: Name
    station: Name
    frame: Name
    site_ned_m: tuple[float, float, float]
    cov3: Matrix

    _C_ok = field_validator("cov3")(classmethod(lambda cls, v: _square(v, 3, "cov3")))


class Traverse(_T):
    schema_id: Literal["mastaim.traverse/1"] = TRAVERSE_SCHEMA
    frames: list[SiteFrame]
    links: list[FrameLink] = []
    stations: list[StationRecord]
    edges: list[Edge] = []
    targets: list[CataloguedTarget] = []
    solver: dict = {}  # what the graph solve reported (iterations, error before/after)

    # ------------------------------------------------------------------ lookups
    def station(self, sid: str) -> StationRecord:
        for s in self.stations:
            if s.id == sid:
                return s
        raise KeyError(f"no station {sid!r} in the traverse (stations: {', '.join(s.id for s in self.stations)})")

    def require_station(self, sid: str, field: str) -> StationRecord:
        """The station ``sid``; BadInput naming ``field``, the value and the traverse's stations when it has none."""
        if sid not in [s.id for s in self.stations]:
            raise BadInput(f"no station {sid!r} in the traverse (stations: {', '.join(s.id for s in self.stations)})",
                           field=field)
        return self.station(sid)

    def frame(self, name: str) -> SiteFrame:
        for f in self.frames:
            if f.name == name:
                return f
        raise KeyError(f"no site frame {name!r} in the traverse (frames: {', '.join(f.name for f in self.frames)})")

    # ------------------------------------------------------------------ frames
    def transform_between(self, frame_a: str, frame_b: str) -> tuple[np.ndarray, np.ndarray]:
        """``T_a_b`` (maps frame-b coordinates into frame a) and its 6x6 covariance, composed along the links
        (the only way coordinates move between site frames); KeyError when no chain of links joins them."""
        self.frame(frame_a), self.frame(frame_b)
        adj: dict[str, list[tuple[str, np.ndarray, np.ndarray]]] = {}
        for ln in self.links:
            T, C = ln.pose.matrix, ln.pose.cov
            adj.setdefault(ln.parent, []).append((ln.child, T, C))
            adj.setdefault(ln.child, []).append((ln.parent, *invert(T, C)))
        best = {frame_a: (np.eye(4), np.zeros((6, 6)))}
        todo = deque([frame_a])
        while todo:  # breadth first: the links form a tree, so the chain is unique
            f = todo.popleft()
            for g, T, C in adj.get(f, []):
                if g not in best:
                    best[g] = compose(*best[f], T, C)
                    todo.append(g)
        if frame_b not in best:
            raise KeyError(f"no chain of links joins site frames {frame_a!r} and {frame_b!r}")
        return best[frame_b]

    def pose_in(self, sid: str, frame: str) -> tuple[np.ndarray, np.ndarray]:
        """A station's solved pose ``T_frame_rover`` and covariance in ``frame`` (through the links)."""
        s = self.station(sid)
        p = s.pose or s.telemetry
        return compose(*self.transform_between(frame, p.frame), p.matrix, p.cov)

    def target_in(self, tid: str, frame: str) -> tuple[np.ndarray, np.ndarray]:
        """A catalogued target's point and 3x3 covariance in ``frame`` (through the links)."""
        t = next((t for t in self.targets if t.id == tid), None)
        if t is None:
            raise KeyError(f"no target {tid!r} in the traverse catalogue")
        return transform_point(*self.transform_between(frame, t.frame), np.array(t.site_ned_m), np.array(t.cov3))

    def pose_of_workspace(self, workspace: str | Path, frame: str, file: str | None = None,
                          option: str | None = None) -> tuple[str, np.ndarray, np.ndarray]:
        """(station id, ``T_frame_rover``, covariance) of the station whose workspace is ``workspace`` (the pose a
        later day takes as its previous station's); BadInput when the traverse does not hold it."""
        w = Path(workspace).resolve()
        s = next((s for s in self.stations if Path(s.workspace).resolve() == w), None)
        if s is None:
            raise BadInput(f"holds no station of workspace {w} (its workspaces: "
                           f"{', '.join(str(s.workspace) for s in self.stations)})", file=file, field=option)
        if frame not in [f.name for f in self.frames]:
            raise BadInput(f"has no site frame {frame!r} (frames: {', '.join(f.name for f in self.frames)})",
                           file=file, field=option)
        return (s.id, *self.pose_in(s.id, frame))

    # ------------------------------------------------------------------ files
    def save(self, folder: str | Path) -> Path:
        """Write ``folder/traverse.json`` atomically."""
        return atomic_write_text(Path(folder) / TRAVERSE_FILE, self.model_dump_json(indent=1) + "\n")

    @classmethod
    def load(cls, folder: str | Path, option: str | None = None) -> Traverse:
        """Read ``folder/traverse.json`` strictly (BadInput naming the file and field on any problem)."""
        path = Path(folder) / TRAVERSE_FILE
        if not path.is_file():
            raise BadInput("no traverse here (no traverse.json)", file=str(Path(folder)), field=option)
        tr = load_model(path, cls, what="a traverse").model
        tr.check(path)
        return tr

    def check(self, path: Path | None = None) -> None:
        """The references between records hold (frames, stations, links form a tree)."""
        names = [f.name for f in self.frames]
        ids = [s.id for s in self.stations]
        where = str(path) if path else None
        for what, vals in (("frames", names), ("stations", ids)):
            dup = {v for v in vals if vals.count(v) > 1}
            if dup:
                raise BadInput(f"{what} named twice: {min(dup)!r}", file=where, field=what)
        for i, s in enumerate(self.stations):
            for fld, fr in (("frame", s.frame), ("telemetry.frame", s.telemetry.frame),
                            ("pose.frame", s.pose.frame if s.pose else s.frame)):
                if fr not in names:
                    raise BadInput(f"names site frame {fr!r}, not one of {names}", file=where,
                                   field=f"stations[{i}].{fld}")
        for i, e in enumerate(self.edges):
            for fld in ("from_station", "to_station"):
                if getattr(e, fld) not in ids:
                    raise BadInput(f"names station {getattr(e, fld)!r}, not one of {ids}", file=where,
                                   field=f"edges[{i}].{fld}")
        for i, t in enumerate(self.targets):
            if t.frame not in names:
                raise BadInput(f"names site frame {t.frame!r}, not one of {names}", file=where, field=f"targets[{i}].frame")
        if len(self.links) != len(self.frames) - 1 or {ln.child for ln in self.links} != set(names[1:]):
            raise BadInput("every site frame after the first needs exactly one link to its parent", file=where,
                           field="links")
