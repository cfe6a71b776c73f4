"""The traverse behind the picking page (issue 30 item 6): read only, except the hand-off it asks for.

    TraverseView.of(ws, given)          the traverse of ``mastaim serve WS --traverse DIR`` (else the one the
                                        workspace's day was run with, ``mastaim run --traverse``), or None
    view.info(station_id)               stations in order, the path and its 3-sigma ellipses, earlier targets
    view.hand_over(station_id, target)  the traverse hand-off of one earlier target to the station

Frames.  The page draws a station in its DEM's frame: the site frame its telemetry names, the rover where its
telemetry puts it (``T_tel``).  A point ``p_F`` of the traverse products' frame ``F`` (the traverse's first site
frame, :mod:`pipeline.traverse.products`) is drawn at ``T_tel inv(T_F_rover) p_F``, ``T_F_rover`` the graph's
pose of the station moved into ``F`` through the links: where the point is relative to the corrected rover, as
the day's terrain puts the rover.  The path and the ellipses are the traverse products' ``path.geojson`` when
the traverse was built with its products (else the same document made now by the function that writes it).

The hand-over is :func:`pipeline.app.traverse_handoff.handoffs_to`, what ``mastaim traverse-handoff DIR
--to-station ID --target T`` runs, not saved (the page shows it; the verb writes ``DIR/handoffs/ID.json``).
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from pipeline.errors import BadInput
from pipeline.files.strict_io import parse_json, read_bytes, read_data
from pipeline.geometry.frames import invert_T
from pipeline.products.results import Command
from pipeline.traverse.model import TRAVERSE_FILE, Traverse

from .models import EarlierTarget, Ellipse, HandOver, TraverseInfo, TraverseStation

PRODUCTS_DIR = "products"  # as pipeline.app.traverse writes them


class TraverseView:
    def __init__(self, folder: Path):
        self.folder = Path(folder).resolve()
        self._lock = threading.Lock()  # one hand-off at a time (each opens the station's day)
        self._tr: tuple[int, Traverse] | None = None
        self.traverse()

    @classmethod
    def of(cls, ws: Path, given: str | Path | None) -> TraverseView | None:
        """The traverse the page shows for workspace ``ws``: ``given`` (``--traverse``), else the one its day was
        run with; BadInput when it does not hold ``ws``."""
        folder = Path(given) if given is not None else None
        if folder is None:
            from pipeline.app.day import recorded_request

            try:
                folder = recorded_request(Path(ws)).traverse
            except BadInput:
                folder = None
            if folder is None or not (Path(folder) / TRAVERSE_FILE).is_file():
                return None
        view = cls(folder)
        view.station_of(ws)
        return view

    def traverse(self) -> Traverse:
        """``DIR/traverse.json``, read again when it changed (``mastaim traverse`` updates it)."""
        f = self.folder / TRAVERSE_FILE
        m = f.stat().st_mtime_ns if f.is_file() else None
        if self._tr is None or self._tr[0] != m:
            self._tr = (m, Traverse.load(self.folder, "--traverse"))
        return self._tr[1]

    def station_of(self, ws: Path) -> str:
        tr = self.traverse()
        return tr.pose_of_workspace(ws, tr.frames[0].name, file=str(self.folder / TRAVERSE_FILE),
                                    option="--traverse")[0]

    def workspace(self, sid: str) -> Path:
        return Path(self.traverse().require_station(sid, "station").workspace)

    # ------------------------------------------------------------------ what the page draws
    def _to_page(self, tr: Traverse, sid: str, frame: str) -> np.ndarray:
        """``T_page_F``: points of frame ``F`` into station ``sid``'s DEM frame (see the module's frames)."""
        T_F_k = tr.pose_in(sid, frame)[0]
        return tr.station(sid).telemetry.matrix @ invert_T(T_F_k)

    def _path_doc(self, tr: Traverse) -> tuple[dict, str, str]:
        """(path GeoJSON, its frame, where it came from)."""
        prod = self.folder / PRODUCTS_DIR
        gj, pj = prod / "path.geojson", prod / "products.json"
        if gj.is_file() and pj.is_file() and gj.stat().st_mtime_ns >= (self.folder / TRAVERSE_FILE).stat().st_mtime_ns:
            frame = read_data(pj)[0]["frame"]
            return parse_json(read_bytes(gj).decode(), gj), frame, str(gj)
        from pipeline.traverse.products import path_geojson

        frame = tr.frames[0].name
        return path_geojson(tr, frame, []), frame, "made now (the traverse has no products yet)"

    def info(self, sid: str) -> TraverseInfo:
        tr = self.traverse()
        tr.require_station(sid, "station")  # 400 naming station, the value and the stations
        ids = [s.id for s in tr.stations]
        k = ids.index(sid)
        doc, frame, source = self._path_doc(tr)
        M = self._to_page(tr, sid, frame)

        def page(n: float, e: float, d: float) -> tuple[float, float]:
            p = M[:3, :3] @ np.array([n, e, d]) + M[:3, 3]
            return float(p[0]), float(p[1])

        feats = doc["features"]
        down = {f["properties"]["id"]: f["properties"]["position_ned_m"][2] for f in feats
                if f["properties"].get("kind") == "station"}
        stations, ellipses, path = [], [], []
        for f in feats:
            pr = f["properties"]
            if pr.get("kind") == "station":
                s = tr.station(pr["id"])
                n, e, d = pr["position_ned_m"]
                ax = next(v for key, v in pr.items() if key.startswith("ellipse_"))
                stations.append(TraverseStation(
                    id=s.id, order=pr["order"], workspace=str(s.workspace), frame=s.frame, source=s.source,
                    current=s.id == sid, earlier=ids.index(s.id) < k, position_ne_m=page(n, e, d),
                    heading_deg=pr["heading_deg"], sigma_heading_deg=pr["sigma_heading_deg"],
                    ellipse_3sigma_m=(ax["semi_major"], ax["semi_minor"], ax["azimuth_deg"])))
            elif pr.get("kind", "").startswith("ellipse_"):
                d = down[pr["station"]]
                ellipses.append(Ellipse(station=pr["station"], k_sigma=float(pr["kind"].split("_")[1][:-5]),
                                        ring_ne_m=[page(n, e, d) for e, n in f["geometry"]["coordinates"][0]]))
            elif pr.get("kind") == "path":
                path = [page(n, e, down[s]) for (e, n), s in zip(f["geometry"]["coordinates"], pr["stations"])]
        return TraverseInfo(folder=str(self.folder), frame=frame, path_source=source, current=sid,
                            stations=sorted(stations, key=lambda s: s.order), path_ne_m=path, ellipses=ellipses,
                            targets=self.earlier_targets(tr, sid, frame, M))

    def earlier_targets(self, tr: Traverse, sid: str, frame: str, M: np.ndarray) -> list[EarlierTarget]:
        """The earlier stations' commands and refusals (the traverse products' marks), drawn on this station."""
        from pipeline.traverse.products import sheet_targets

        ids = [s.id for s in tr.stations]
        earlier = set(ids[: ids.index(sid)])
        out = []
        for t in sheet_targets(tr, frame):
            if t.station not in earlier:
                continue
            ne = None
            if t.ne_m is not None:
                p = M[:3, :3] @ np.array([t.ne_m[0], t.ne_m[1], -t.up_m]) + M[:3, 3]
                ne = (float(p[0]), float(p[1]))
            out.append(EarlierTarget(id=t.id, station=t.station, status=t.status, check=t.check, reason=t.reason,
                                     note=t.note, site_ne_m=ne, can_hand_over=t.check == "science_range"))
        return out

    # ------------------------------------------------------------------ the hand-off
    def hand_over(self, sid: str, target_id: str) -> HandOver:
        """``target_id`` of an earlier station handed to station ``sid`` (``mastaim traverse-handoff``'s code)."""
        from pipeline.app.traverse_handoff import handoffs_to

        self.workspace(sid)
        cli = f"mastaim traverse-handoff {self.folder} --to-station {sid} --target {target_id}"
        with self._lock:
            try:
                res = handoffs_to(self.folder, sid, [target_id], save=False)
            except BadInput as exc:  # the verb's one line, naming the page's field
                msg = str(exc).split("--target: ", 1)[-1]
                raise BadInput(msg, field="target_id") from None
        decision = (res.commands or res.refused)[0]
        d = res.detail[target_id]
        return HandOver(target_id=target_id, from_station=d["from_station"], to_station=sid, frame=res.frame,
                        command=decision if isinstance(decision, Command) else None,
                        refusal=None if isinstance(decision, Command) else decision,
                        chain=d["chain"], connection=d["kind"], stations=d["stations"],
                        sigma_position_m=d["sigma_position_m"], sigma_heading_deg=d["sigma_heading_deg"],
                        position=d.get("position") or {}, cli=cli)
