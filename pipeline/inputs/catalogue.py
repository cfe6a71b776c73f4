"""The target catalogue: an SQLite database in the workspace root.

A target keeps its id from station to station; every pick or hand-off adds an
observation (station, site coordinates in that station's frame, sigma, how).
Hand-off copies the previous workspace's catalogue forward, so the history
travels with the target.
"""

from __future__ import annotations

import json
import sqlite3
from datetime import datetime, timezone
from pathlib import Path

from pipeline.inputs.targets import SCIENCE_RANGE_M

SCHEMA = """
CREATE TABLE IF NOT EXISTS targets (
  id TEXT PRIMARY KEY, first_station TEXT NOT NULL, range_min_m REAL NOT NULL, range_max_m REAL NOT NULL,
  block_json TEXT, bands_json TEXT, note TEXT);
CREATE TABLE IF NOT EXISTS observations (
  seq INTEGER PRIMARY KEY AUTOINCREMENT, target_id TEXT NOT NULL REFERENCES targets(id), station TEXT NOT NULL,
  north_m REAL NOT NULL, east_m REAL NOT NULL, down_m REAL NOT NULL, sigma_m REAL NOT NULL,
  picked_by TEXT NOT NULL, detail_json TEXT, created_utc TEXT NOT NULL);
"""


class Catalogue:
    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.db = sqlite3.connect(self.path)
        self.db.executescript(SCHEMA)

    @classmethod
    def of_workspace(cls, ws: str | Path) -> "Catalogue":
        return cls(Path(ws) / "catalogue.sqlite")

    def carry_from(self, other: "Catalogue | str | Path") -> None:
        """Import every target and observation of another workspace's catalogue not yet here."""
        src = other.path if isinstance(other, Catalogue) else Path(other) / "catalogue.sqlite"
        if not Path(src).exists():
            return
        o = sqlite3.connect(src)
        for row in o.execute("SELECT id, first_station, range_min_m, range_max_m, block_json, bands_json, note FROM targets"):
            self.db.execute("INSERT OR IGNORE INTO targets VALUES (?,?,?,?,?,?,?)", row)
        have = {tuple(r) for r in self.db.execute("SELECT target_id, station, picked_by, created_utc FROM observations")}
        for row in o.execute("SELECT target_id, station, north_m, east_m, down_m, sigma_m, picked_by, detail_json, created_utc "
                             "FROM observations ORDER BY seq"):
            if (row[0], row[1], row[6], row[8]) not in have:
                self.db.execute("INSERT INTO observations (target_id, station, north_m, east_m, down_m, sigma_m, picked_by,"
                                " detail_json, created_utc) VALUES (?,?,?,?,?,?,?,?,?)", row)
        self.db.commit()
        o.close()

    def add(self, target_id: str, station: str, site_ned_m, sigma_m: float, picked_by: str, range_m=SCIENCE_RANGE_M,
            block: dict | None = None, bands=None, note: str | None = None, detail: dict | None = None) -> None:
        self.db.execute("INSERT OR IGNORE INTO targets VALUES (?,?,?,?,?,?,?)",
                        (target_id, station, float(range_m[0]), float(range_m[1]), json.dumps(block) if block else None,
                         json.dumps(list(bands)) if bands else None, note))
        n, e, d = (float(x) for x in site_ned_m)
        same = self.db.execute("SELECT 1 FROM observations WHERE target_id = ? AND station = ? AND picked_by = ? AND "
                               "north_m = ? AND east_m = ? AND down_m = ? AND sigma_m = ?",
                               (target_id, station, picked_by, n, e, d, float(sigma_m))).fetchone()
        if same is not None:  # the same observation again (a re-run of the same day): recorded once
            return
        self.db.execute("INSERT INTO observations (target_id, station, north_m, east_m, down_m, sigma_m, picked_by, detail_json,"
                        " created_utc) VALUES (?,?,?,?,?,?,?,?,?)",
                        (target_id, station, n, e, d, float(sigma_m), picked_by, json.dumps(detail) if detail else None,
                         datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")))
        self.db.commit()

    def drop(self, target_id: str, station: str) -> int:
        """Remove the observations of ``target_id`` made at ``station`` (a pick replaced); how many there were."""
        n = self.db.execute("DELETE FROM observations WHERE target_id = ? AND station = ?", (target_id, station)).rowcount
        self.db.commit()
        return n

    def target(self, target_id: str) -> dict | None:
        r = self.db.execute("SELECT id, first_station, range_min_m, range_max_m, block_json, bands_json, note FROM targets "
                            "WHERE id = ?", (target_id,)).fetchone()
        if r is None:
            return None
        return {"id": r[0], "first_station": r[1], "range_m": (r[2], r[3]), "block": json.loads(r[4]) if r[4] else None,
                "bands_nm": json.loads(r[5]) if r[5] else None, "note": r[6], "history": self.history(target_id)}

    def history(self, target_id: str) -> list[dict]:
        rows = self.db.execute("SELECT station, north_m, east_m, down_m, sigma_m, picked_by, detail_json, created_utc FROM "
                               "observations WHERE target_id = ? ORDER BY seq", (target_id,)).fetchall()
        return [{"station": r[0], "site_ned_m": [r[1], r[2], r[3]], "sigma_m": r[4], "picked_by": r[5],
                 "detail": json.loads(r[6]) if r[6] else None, "created_utc": r[7]} for r in rows]

    def ids(self) -> list[str]:
        return [r[0] for r in self.db.execute("SELECT id FROM targets ORDER BY id")]

    def close(self) -> None:
        self.db.close()

