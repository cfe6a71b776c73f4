"""How a target catalogued at an earlier station of a traverse reaches station k: the best connection between
the two stations and its covariance (SPEC §15; issue 30 item 4).

Two kinds of connection of station ``i`` (where the target was catalogued) to station ``k``:

* ``registration``: a direct registration of the two stations' shared ground (an edge of the traverse, or one
  made for the hand-off), ``T_i_k`` with its covariance as measured;
* ``graph``: the pose graph's relative pose ``T_i_k = inv(T_site_i) T_site_k`` with the covariance of GTSAM's
  *joint* marginal of the two stations (:func:`pipeline.traverse.graph.joint_marginal`): the correlation of two
  poses that rest on the same chain of edges is kept, not summed away.

The best is the one whose covariance puts the target tighter in station k's rover frame.  Every connection
names its chain (the stations between, and the kind of each hop) for the command's detail and a refusal's
reason.  Covariances are in :data:`~pipeline.traverse.uncertain.COV_ORDER`, a left perturbation in the axes of
``i``'s rover frame.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from pipeline.geometry.frames import invert_T, skew

from .graph import Between, joint_marginal
from .model import Traverse
from .uncertain import invert


@dataclass(frozen=True)
class Connection:
    """``T_i_k`` (station k's rover in station i's rover frame) and its 6x6 covariance (i's rover axes)."""

    from_station: str
    to_station: str
    kind: str  # "registration" | "graph"
    T_i_k: np.ndarray
    cov6: np.ndarray
    chain: tuple[str, ...]  # the stations from i to k
    hops: tuple[str, ...]  # the kind of each hop (odometry / registration / loop closure)
    detail: dict = field(default_factory=dict)

    @property
    def sigma_heading_deg(self) -> float:
        """The heading sigma: the rotation about rover up (rover X, R_FRD_ROVER), index 0 of the covariance in
        i's rover axes (index 2 is about rover Z, forward: roll)."""
        return float(np.rad2deg(np.sqrt(max(float(self.cov6[0, 0]), 0.0))))

    @property
    def text(self) -> str:
        """The chain named, e.g. ``A -[registration]-> B -[odometry]-> C (graph: joint marginal of A, C)``."""
        s = self.chain[0]
        for h, b in zip(self.hops, self.chain[1:]):
            s += f" -[{h}]-> {b}"
        how = (f"graph: GTSAM joint marginal of {self.from_station} and {self.to_station}" if self.kind == "graph"
               else "direct registration of their shared ground")
        sig = np.sqrt(np.clip(np.diag(self.cov6), 0, None))
        return (f"{s} ({how}; sigma {1000 * float(np.linalg.norm(sig[3:])):.0f} mm, "
                f"{self.sigma_heading_deg:.3f} deg about rover up)")


def relative_cov(joint12: np.ndarray, T_i: np.ndarray, T_k: np.ndarray) -> np.ndarray:
    """The covariance of ``inv(T_i) T_k`` (left perturbation, i's axes) from the 12x12 joint covariance of
    ``T_i`` and ``T_k`` (left perturbations in the common frame's axes, i first).  With
    ``R = exp(d) R_est``, ``t = t_est + dt``: ``d_ik = R_i^T (d_k - d_i)``,
    ``dt_ik = R_i^T (skew(t_k - t_i) d_i + dt_k - dt_i)``."""
    Ri = T_i[:3, :3]
    J = np.zeros((6, 12))
    J[:3, :3], J[:3, 6:9] = -Ri.T, Ri.T
    J[3:, :3] = Ri.T @ skew(T_k[:3, 3] - T_i[:3, 3])
    J[3:, 3:6], J[3:, 9:12] = -Ri.T, Ri.T
    C = J @ joint12 @ J.T
    return 0.5 * (C + C.T)


def graph_inputs(tr: Traverse) -> tuple[list[str], str, np.ndarray, np.ndarray, list[Between], dict[str, np.ndarray]]:
    """(order, first frame, the first station's prior pose and covariance, the edges, every solved pose in the
    first frame): the pose graph of the traverse as its record keeps it."""
    root = tr.frames[0].name
    order = [s.id for s in tr.stations]
    first = tr.stations[0].telemetry
    edges = [Between(e.from_station, e.to_station, e.pose.matrix, e.pose.cov) for e in tr.edges]
    poses = {sid: tr.pose_in(sid, root)[0] for sid in order}
    return order, root, first.matrix, first.cov, edges, poses


def _path(tr: Traverse, i: str, k: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The fewest hops from i to k over the traverse's edges, registrations preferred to odometry."""
    def hop(e) -> str:
        return "loop closure" if e.detail.get("loop_closure") else e.kind

    best: tuple | None = None
    for kinds in (("registration",), ("registration", "odometry")):
        adj: dict[str, list[tuple[str, str]]] = {}
        for e in tr.edges:
            if e.kind in kinds:
                adj.setdefault(e.from_station, []).append((e.to_station, hop(e)))
                adj.setdefault(e.to_station, []).append((e.from_station, hop(e)))
        prev: dict[str, tuple[str, str] | None] = {i: None}
        todo = deque([i])
        while todo:
            a = todo.popleft()
            for b, h in adj.get(a, []):
                if b not in prev:
                    prev[b] = (a, h)
                    todo.append(b)
        if k in prev:
            chain, hops, c = [k], [], k
            while prev[c] is not None:
                c, h = prev[c]
                chain.append(c)
                hops.append(h)
            best = (tuple(reversed(chain)), tuple(reversed(hops)))
            break
    return best if best is not None else ((i, k), ("none",))


def graph_connection(tr: Traverse, i: str, k: str) -> Connection:
    """Station k from station i through the pose graph: the relative pose and its covariance from GTSAM's joint
    marginal of the two stations."""
    order, _, T0, C0, edges, poses = graph_inputs(tr)
    J = joint_marginal(order, T0, C0, edges, poses, (i, k))
    T_i_k = invert_T(poses[i]) @ poses[k]
    chain, hops = _path(tr, i, k)
    return Connection(i, k, "graph", T_i_k, relative_cov(J, poses[i], poses[k]), chain, hops,
                      {"edges": len(edges), "stations": len(order)})


def registrations_between(tr: Traverse, i: str, k: str) -> list[Connection]:
    """The traverse's direct registrations of stations i and k (either direction), as ``T_i_k``."""
    out = []
    for e in tr.edges:
        if e.kind != "registration" or {e.from_station, e.to_station} != {i, k}:
            continue
        T, C = (e.pose.matrix, e.pose.cov) if e.from_station == i else invert(e.pose.matrix, e.pose.cov)
        h = "loop closure" if e.detail.get("loop_closure") else "registration"
        out.append(Connection(i, k, "registration", T, C, (i, k), (h,), dict(e.detail)))
    return out


def target_cov_at(conn: Connection, p_i: np.ndarray, cov_p: np.ndarray) -> np.ndarray:
    """The 3x3 covariance of a target at ``p_i`` (i's rover frame, covariance ``cov_p``) in k's rover frame
    through ``conn``: ``p_k = inv(T_i_k) p_i``."""
    T = conn.T_i_k
    R = T[:3, :3]
    v = np.asarray(p_i, float) - T[:3, 3]
    J = np.hstack([R.T @ skew(v), -R.T])
    return J @ conn.cov6 @ J.T + R.T @ cov_p @ R


def best_connection(tr: Traverse, i: str, k: str, p_i: np.ndarray, cov_p: np.ndarray,
                    extra: list[Connection] = ()) -> tuple[Connection, list[Connection]]:
    """(the best connection of i to k for a target at ``p_i`` in i's rover frame, every candidate): the graph's
    and every direct registration (the traverse's, and ``extra`` made for the hand-off); the best puts the target
    tightest (smallest trace of its covariance) in k's rover frame."""
    cands = [graph_connection(tr, i, k), *registrations_between(tr, i, k), *extra]
    score = [float(np.trace(target_cov_at(c, p_i, cov_p))) for c in cands]
    return cands[int(np.argmin(score))], cands
