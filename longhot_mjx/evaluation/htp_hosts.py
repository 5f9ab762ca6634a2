"""The hosts of the HTP evaluation's agents: one `HTPAgent` per world, in this process or in worker processes.

Host-only. The scheduler (`evaluation.htp`) hands a host a job, the slots of one device group and their
rows of the batch step's host outputs, and gets back one decision (action, object-nav target, object-nav
reset) per slot. `LocalAgents` steps its jobs in this process when asked (`run_one`), so the scheduler can
step one group's agents while the device steps another; `ProcessAgents` is one spawned worker process
holding the agents of some slots, and `AgentWorkers` starts them and collects their decisions from one
shared queue, raising if a worker dies or fails.
"""

from __future__ import annotations

import contextlib
import os
import queue
import time
from collections import deque
from collections.abc import Callable, Sequence

import cv2
import numpy as np

from longhot_mjx.agents.htp.agent import ColourObjectNav, HTPAgent, HTPConfig, HTPObservation
from longhot_mjx.agents.htp.weighting import ExplorationScores, FrameExplorationScores


def host_observation(out: dict[str, np.ndarray], j: int) -> HTPObservation:
    """The `HTPObservation` of row `j` of a batch step's host outputs (`evaluation.htp_step.HOST_KEYS`)."""
    det = out.get("detections")
    fe = out.get("exploration")
    z = out.get("latent")
    return HTPObservation(
        depth=out["depth"][j],
        odometry=out["odometry"][j],
        hand=out["hand"][j],
        goal_state=out["goal_state"][j],
        closeness=out["closeness"][j],
        collided=bool(out["collided"][j]),
        detections=None if det is None else det[j],
        exploration=None if fe is None else fe[j],
        latent=None if z is None else z[j],
    )


OBS_KEYS = (
    "depth",
    "odometry",
    "hand",
    "goal_state",
    "closeness",
    "collided",
    "detections",
    "exploration",
    "latent",
)
#: Seconds between liveness checks of the agent processes while waiting for their decisions.
_POLL_SECONDS = 1.0

Decisions = list[tuple[int, int, bool]]  # (action, nav_target, nav_reset) per slot of a job


#: A picklable factory of one agent's exploration-score source (`evaluation.htp_setup.HTPSetup.scores`);
#: True stands for HTP-CNN's `FrameExplorationScores`, None / False for NearestFrontier. A factory with a
#: ``for_slot(slot)`` method makes each slot's own source with it (e.g. seeded by the slot, as HTP-GCN's
#: Q-learning collection does), so a slot's source is the same in whichever process it lives.
Scores = Callable[[], ExplorationScores] | bool | None


def make_agent(htp_config: HTPConfig, colour_nav: bool, scores: Scores = None, slot: int = 0) -> HTPAgent:
    """Slot `slot`'s `HTPAgent`: colour object-nav, or delegation to the batch step's object-nav policy;
    with `scores`, weighted frontier exploration by the source it makes (HTP-CNN, HTP-GCN)."""
    nav = ColourObjectNav(htp_config.min_detection_pixels) if colour_nav else None
    if scores is True:
        source: ExplorationScores | None = FrameExplorationScores()
    elif hasattr(scores, "for_slot"):
        source = scores.for_slot(int(slot))  # type: ignore[union-attr]
    else:
        source = scores() if callable(scores) else None
    return HTPAgent(htp_config, nav, source)


def _harvest(agents: dict[int, HTPAgent]) -> dict[int, object]:
    """Slot -> the ``log`` of its agent's exploration-score source (None where it keeps none)."""
    return {s: getattr(a.exploration, "log", None) for s, a in agents.items()}


def _step_agents(agents: dict[int, HTPAgent], slots: Sequence[int], obs: dict[str, np.ndarray]) -> Decisions:
    out = []
    for j, s in enumerate(slots):
        d = agents[int(s)].step(host_observation(obs, j))
        out.append((d.action, d.nav_target, d.nav_reset))
    return out


class LocalAgents:
    """The agents of some slots in this process. `submit` queues a job (slots and their observations),
    `run_one` steps the oldest queued job and returns its slots and decisions."""

    def __init__(self, slots: Sequence[int], htp_config: HTPConfig, colour_nav: bool, scores: Scores = None):
        self.agents = {int(s): make_agent(htp_config, colour_nav, scores, int(s)) for s in slots}
        self._jobs: deque[tuple[np.ndarray, dict[str, np.ndarray]]] = deque()

    @classmethod
    def of(cls, agents: dict[int, HTPAgent]) -> LocalAgents:
        """Hosts for agents made by the caller (slot -> agent)."""
        host = cls.__new__(cls)
        host.agents = {int(s): a for s, a in agents.items()}
        host._jobs = deque()
        return host

    def reset(self, slot: int, colours: np.ndarray, seed: tuple[int, int] | None = None) -> None:
        """Start slot `slot`'s episode; `seed` (evaluation seed, episode index) keys its ablations' draws."""
        self.agents[int(slot)].reset(colours, seed)

    def submit(self, slots: np.ndarray, obs: dict[str, np.ndarray]) -> None:
        self._jobs.append((slots, obs))

    @property
    def queued(self) -> int:
        return len(self._jobs)

    def run_one(self) -> tuple[np.ndarray, Decisions]:
        slots, obs = self._jobs.popleft()
        return slots, _step_agents(self.agents, slots, obs)

    def harvest(self) -> dict[int, object]:
        """Slot -> its exploration-score source's ``log`` (None where it keeps none)."""
        return _harvest(self.agents)


def _agent_process(
    inbox, outbox, worker: int, slots: Sequence[int], htp_config: HTPConfig, colour_nav: bool, scores: Scores
):
    """A worker process holding the agents of `slots` (see `ProcessAgents`): steps each job of `inbox`
    and puts ``("ok", worker, (slots, decisions), busy seconds)`` on `outbox`."""
    import traceback

    # One thread each: the agent processes already fill the cores, and OpenCV's pool of one thread per
    # core in every one of them would contend for the cores on the map operations.
    cv2.setNumThreads(1)
    agents = LocalAgents(slots, htp_config, colour_nav, scores)
    outbox.put(("ready", worker, None, 0.0))
    while True:
        msg = inbox.get()
        if msg is None:
            return
        if msg == "harvest":  # the run is over: send the score sources' logs back
            outbox.put(("harvest", worker, agents.harvest(), 0.0))
            continue
        resets, step_slots, obs = msg
        t0 = time.perf_counter()
        try:
            for slot, colours, seed in resets:
                agents.reset(slot, colours, seed)
            decisions = _step_agents(agents.agents, step_slots, obs)
            outbox.put(("ok", worker, (step_slots, decisions), time.perf_counter() - t0))
        except Exception:  # report to the parent, which raises
            outbox.put(("error", worker, traceback.format_exc(), 0.0))


class ProcessAgents:
    """The agents of some slots in a worker process (spawned: the parent runs JAX's threads). Jobs go
    through the worker's own queue (`submit` does not wait for the worker), decisions come back on the
    queue shared by all workers (`AgentWorkers.get`)."""

    def __init__(
        self,
        ctx,
        outbox,
        worker: int,
        slots: Sequence[int],
        htp_config: HTPConfig,
        colour_nav: bool,
        scores: Scores = None,
    ):
        self._inbox = ctx.Queue()
        self._proc = ctx.Process(
            target=_agent_process,
            args=(self._inbox, outbox, worker, list(map(int, slots)), htp_config, colour_nav, scores),
            daemon=True,
        )
        self._proc.start()
        self._resets: list[tuple[int, np.ndarray, tuple[int, int] | None]] = []
        self.outstanding = 0  # jobs submitted and not answered

    @property
    def alive(self) -> bool:
        return self._proc.is_alive()

    def reset(self, slot: int, colours: np.ndarray, seed: tuple[int, int] | None = None) -> None:
        self._resets.append((int(slot), np.asarray(colours), seed))

    def submit(self, slots: np.ndarray, obs: dict[str, np.ndarray]) -> None:
        self._inbox.put((self._resets, slots, obs))
        self._resets = []
        self.outstanding += 1

    def ask_harvest(self) -> None:
        """Ask the worker for its slots' score-source logs (answered on the shared queue)."""
        self._inbox.put("harvest")

    def close(self) -> None:
        try:
            self._inbox.put(None)
        except (ValueError, OSError):
            pass
        self._proc.join(timeout=5)
        if self._proc.is_alive():
            self._proc.terminate()
        self._inbox.cancel_join_thread()


# Thread pools sized to the machine in every agent process would contend for the cores those processes fill.
CHILD_THREADS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@contextlib.contextmanager
def _single_threaded_children():
    """Processes started inside see one thread for OpenMP and BLAS (read at their import of numpy)."""
    saved = {k: os.environ.get(k) for k in CHILD_THREADS}
    os.environ.update(dict.fromkeys(CHILD_THREADS, "1"))
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class AgentWorkers:
    """The agent processes and their shared queue of decisions."""

    def __init__(
        self,
        slot_sets: Sequence[Sequence[int]],
        htp_config: HTPConfig,
        colour_nav: bool,
        scores: Scores = None,
    ):
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")
        self._outbox = ctx.Queue()
        self.procs: list[ProcessAgents] = []
        try:
            with _single_threaded_children():
                for w, slots in enumerate(slot_sets):
                    self.procs.append(
                        ProcessAgents(ctx, self._outbox, w, slots, htp_config, colour_nav, scores)
                    )
            for _ in self.procs:
                status, _, _, _ = self._get(timeout=None)
                if status != "ready":
                    raise RuntimeError("an HTP agent process did not start")
        except BaseException:
            self.close()
            raise

    @property
    def outstanding(self) -> int:
        return sum(p.outstanding for p in self.procs)

    def _get(self, timeout: float | None):
        """The next message of the shared queue; raises if a worker died while we wait."""
        while True:
            try:
                return self._outbox.get(timeout=_POLL_SECONDS if timeout is None else timeout)
            except queue.Empty:
                if any(not p.alive for p in self.procs):
                    raise RuntimeError("an HTP agent process died") from None
                if timeout is not None:
                    raise

    def get(self, block: bool) -> tuple[np.ndarray, Decisions, float] | None:
        """One worker's answered job (slots, decisions, its busy seconds), or None if none is waiting and
        not `block`."""
        try:
            status, w, value, busy = self._get(None if block else 0.0)
        except queue.Empty:
            return None
        if status != "ok":
            raise RuntimeError(f"an HTP agent process failed:\n{value}")
        self.procs[w].outstanding -= 1
        slots, decisions = value
        return slots, decisions, busy

    def harvest(self) -> dict[int, object]:
        """Slot -> its exploration-score source's ``log``, from every worker (after the run: no job may be
        outstanding)."""
        if self.outstanding:
            raise RuntimeError(f"{self.outstanding} HTP jobs are still outstanding")
        for p in self.procs:
            p.ask_harvest()
        out: dict[int, object] = {}
        for _ in self.procs:
            status, _, value, _ = self._get(timeout=None)
            if status != "harvest":
                raise RuntimeError(f"an HTP agent process failed:\n{value}")
            out.update(value)
        return out

    def close(self) -> None:
        for p in self.procs:
            p.close()
        self._outbox.cancel_join_thread()


__all__ = [
    "CHILD_THREADS",
    "OBS_KEYS",
    "AgentWorkers",
    "Decisions",
    "LocalAgents",
    "ProcessAgents",
    "host_observation",
    "make_agent",
]
