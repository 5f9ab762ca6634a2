"""HTP's object-nav component as the agent sees it (host-only, NumPy): the pluggable last-mile navigator.

`ObjectNav` is the protocol; `DelegatedObjectNav` returns `DELEGATE`, so that the batch step executes the
PPO object-nav checkpoint's action for the target (computed inside jit, `evaluation.htp_step`);
`ColourObjectNav` needs no checkpoint: it finds the target by its colour in the RGB image (per-object pixel
counts and mean camera-frame hit points, ``HTPObservation.detections``) and drives to the estimated centre
with the agent's A* controller (see its docstring). `estimate_centre` turns a detection into an
odometry-frame object centre (also used for the passable objects of `passable.PassableObjectsMap`).
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from longhot_mjx.agents.htp.astar import face_heading
from longhot_mjx.agents.htp.interface import DELEGATE, HTPConfig, HTPObservation
from longhot_mjx.env.config import FORWARD, TURN_LEFT
from longhot_mjx.scenes.objects import OBJECT_RADIUS


class NavHost(Protocol):
    """What an object-nav component may use of the agent driving it (`agent.HTPAgent`)."""

    config: HTPConfig

    def drive_to(self, goal_xy: np.ndarray, obs: HTPObservation) -> int | None:
        """The agent's A* action towards odometry-frame `goal_xy`; None once reached or unreachable."""
        ...


class ObjectNav(Protocol):
    """The object-nav component as the agent sees it (host side)."""

    #: Whether `HTPObservation.detections` must be filled.
    needs_detections: bool

    def reset(self) -> None:
        """A new episode."""

    def start(self, target: int) -> None:
        """A new hand-over for object `target`."""

    def act(self, agent: NavHost, obs: HTPObservation, target: int) -> int:
        """The action towards object `target` (a FORWARD/TURN action, or `DELEGATE`)."""


class DelegatedObjectNav:
    """The PPO object-nav checkpoint: its action is computed in the batch step (returns `DELEGATE`)."""

    needs_detections = False

    def reset(self) -> None:
        pass

    def start(self, target: int) -> None:
        pass

    def act(self, agent: NavHost, obs: HTPObservation, target: int) -> int:
        return DELEGATE


class ColourObjectNav:
    """Object-nav without a checkpoint: find the target by its colour, A* to its estimated centre.

    Each step, when at least ``min_detection_pixels`` pixels show the target's colour, its centre is
    estimated as the mean hit point of those pixels pushed one object radius further along the view ray,
    in the odometry frame; the latest estimate is kept for the hand-over. The agent's A* controller drives
    to it (the map marks objects occupied, so the goal snaps to the nearest reachable cell); once there it
    faces the estimate and goes FORWARD (objects do not block motion). With no estimate yet it turns in
    place (TURN_LEFT) to look for the target. A heuristic stand-in for the learned policy, documented as
    such in results: its perception is the colour classifier of `evaluation.htp_step` (exact for the
    in-jit renderer's shading).
    """

    needs_detections = True

    def __init__(self, min_pixels: int = 3):
        self.min_pixels = int(min_pixels)
        self.reset()

    def reset(self) -> None:
        self.estimate: np.ndarray | None = None
        self._target = -1

    def start(self, target: int) -> None:
        self._target = int(target)
        self.estimate = None

    def act(self, agent: NavHost, obs: HTPObservation, target: int) -> int:
        if obs.detections is None:
            raise ValueError("ColourObjectNav needs HTPObservation.detections (the batch step's colours)")
        if int(target) != self._target:
            self.start(target)
        pose = np.asarray(obs.odometry, np.float64)
        det = np.asarray(obs.detections, np.float64)[int(target)]
        if det[0] >= self.min_pixels:
            self.estimate = estimate_centre(pose, det[1], det[2])
        if self.estimate is None:
            return TURN_LEFT
        nav = agent.drive_to(self.estimate, obs)
        if nav is not None:
            return nav
        bearing = math.atan2(self.estimate[1] - pose[1], self.estimate[0] - pose[0])
        turn = face_heading(float(pose[2]), bearing, agent.config.orient_tolerance_deg)
        return FORWARD if turn is None else turn


def estimate_centre(pose: np.ndarray, forward: float, right: float, radius: float = OBJECT_RADIUS):
    """float64 ``(2,)`` odometry-frame centre of a cylinder whose visible surface averages at camera-frame
    (`forward`, `right`) metres from the agent at `pose` (x, y, yaw): that point, `radius` further on."""
    dist = math.hypot(forward, right)
    scale = (dist + radius) / dist if dist > 1e-6 else 1.0
    f, r = forward * scale, right * scale
    c, s = math.cos(float(pose[2])), math.sin(float(pose[2]))
    return np.array([pose[0] + f * c + r * s, pose[1] + f * s - r * c])


__all__ = ["ColourObjectNav", "DelegatedObjectNav", "NavHost", "ObjectNav", "estimate_centre"]
