"""The planner actor: a Ray actor that owns one ``EdgeWorker`` (its MuJoCo model, its pre-built R-CTR
SOCPs, the contact synthesiser and the repositioner) and serves roadmap work.

``compute_edge(u, v)`` and ``synthesize_class(c, d)`` never raise: an infeasible or failed solve falls
back inside CtrTrajOpt (CTR → R-CTR → R-CTR with slack, then a halved radius), and anything that still
fails comes back as a result with ``ok: False`` and the error, logged, so one bad edge never costs the
actor. An actor that dies (its process killed) is restarted by Ray (``max_restarts=-1``); the driver
sees the lost call as ``RayActorError`` and resubmits it (``cluster/ctr.py``).

``chaos`` (tests only): {"kill_edge": edge id, "marker": path}. The first time that edge is computed
the actor process exits mid-edge (the marker file records that it did, across the restart).
"""

from __future__ import annotations

import logging
import os

from dexray.planners.ctr.roadmap import EdgeWorker, RoadmapParams, edge_id

log = logging.getLogger(__name__)
THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


class PlannerActor:
    def __init__(self, params: dict, chaos: dict | None = None):
        for k, v in THREAD_ENV.items():
            os.environ.setdefault(k, v)
        self.params = RoadmapParams.from_dict(params)
        self.worker = EdgeWorker(self.params)
        self.chaos = chaos or {}
        self.pid = os.getpid()

    def ping(self) -> int:
        return self.pid

    def synthesize_class(self, c: int, d: int) -> dict:
        out = self.worker.synthesize_class(c, d)
        if not out["ok"]:
            log.warning("contact synthesis for class (%d, %+d) failed: %s", c, d, out.get("error"))
        return {"c": c, "d": d, "pid": self.pid, **out}

    def compute_edge(self, u: dict, v: dict) -> dict:
        eid = edge_id(u["id"], v["id"])
        marker = self.chaos.get("marker")
        if self.chaos.get("kill_edge") == eid and marker and not os.path.exists(marker):
            with open(marker, "w") as f:
                f.write(str(self.pid))
            os._exit(1)  # die mid-edge, as a crashed or preempted worker would
        out = self.worker.compute_edge(u, v)
        if "error" in out:
            log.warning("edge %s failed: %s", eid, out["error"])
        return {"pid": self.pid, **out}


def remote_planner_actor(num_cpus: float = 1.0, max_restarts: int = -1):
    """The Ray actor class (restarted without limit; calls are not retried by Ray: the driver does)."""
    import ray

    return ray.remote(
        num_cpus=num_cpus, max_restarts=max_restarts, max_task_retries=0, runtime_env={"env_vars": THREAD_ENV}
    )(PlannerActor)
