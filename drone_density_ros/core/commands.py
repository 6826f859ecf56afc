"""Which commands a drone takes: the running coordinator's command stream, and nothing else.

Any node on the ROS domain can publish on a drone's ``cmd_accel`` and ``cmd_plan``, and rclpy
gives a subscriber no publisher identity with a message. So a drone recognises the coordinator's
commands by what the coordinator guarantees of every command it sends (:class:`CommandGate`):

* **well formed**: frame ``world``, finite values; otherwise the command is *rejected*;
* **within the drone's limits**: ||u|| <= u_max for every input (the coordinator sends certified
  inputs only, checked to a relative 1e-6 by :func:`.safety.check_plan`; the same tolerance here);
* **on the control grid**: stamp = k dt + lead with a lead of whole periods, so an exact multiple
  of the period in integer nanoseconds (the coordinator stamps ``k dt_ns + lead_ns``, :mod:`.timing`,
  also near the wall-clock epoch); a plan steps by dt;
* **real time only** (lock-step steps on the command stamped with the drone's own time, duplicates
  included): stamped at all (a zero stamp never comes from a running coordinator, whose commands
  take effect a lead after the tick), strictly newer than the last accepted command (the one
  exception is the pair a tick sends, ``cmd_accel`` and ``cmd_plan`` with the same stamp and the same
  first input), and not further ahead of the drone's time than ``max_ahead_ns`` (a command stamped
  far ahead would otherwise make every later command of the coordinator look old).

A well-formed command that fails the rest is *foreign*: dropped, never applied, and it never
replaces the plan in force. A coordinator command that passes but arrives after its stamp is
*late* (the drone's business, :meth:`..nodes.drone_sim.DroneSim._schedule`). This recognises the
coordinator's stream, it does not authenticate it: a node that imitates it exactly is taken for it,
which only DDS security (SROS2) prevents.
"""

from __future__ import annotations

import numpy as np

__all__ = ['COMMAND_FRAME', 'LIMIT_TOL', 'CommandGate']

COMMAND_FRAME = 'world'
"""The frame every command is given in."""

LIMIT_TOL = 1e-6
"""Relative tolerance on ||u|| <= u_max (that of :func:`.safety.check_plan`)."""


class CommandGate:
    """The check of :mod:`this module <.commands>` for one drone.

    Parameters
    ----------
    dt_ns : int
        Control period [ns]: the grid commands are stamped on and the step of a plan.
    u_max : float
        The drone's acceleration limit [m/s^2].
    lockstep : bool
        Lock-step: no stamp, order or horizon checks (the drone steps on the command for its time).
    max_ahead_ns : int
        Real time: the furthest ahead of the drone's time [ns] a command may be stamped.
    """

    def __init__(self, dt_ns: int, u_max: float, *, lockstep: bool = False, max_ahead_ns: int = 1_000_000_000):
        self.dt_ns = int(dt_ns)
        self.u_max = float(u_max)
        self.lockstep = bool(lockstep)
        self.max_ahead_ns = int(max_ahead_ns)
        self.last: tuple[int, np.ndarray] | None = None
        """(stamp [ns], first input) of the last accepted command (real time)."""

    def reset(self) -> None:
        """Forget the last accepted command (ROS time jumped back)."""
        self.last = None

    def malformed(self, frame: str, inputs: np.ndarray) -> str | None:
        """Why a command is not even well formed (then it is *rejected*), or None."""
        if frame != COMMAND_FRAME:
            return f"frame '{frame}' (expected '{COMMAND_FRAME}')"
        if not np.all(np.isfinite(inputs)):
            return f'non-finite values {np.asarray(inputs).tolist()}'
        return None

    def foreign(self, stamp_ns: int, inputs: np.ndarray, step_ns: int, now_ns: int) -> str | None:
        """Why a well-formed command stamped ``stamp_ns`` [ns], with inputs (K, 3) [m/s^2] held ``step_ns`` [ns]
        each, is not the coordinator's, for a drone whose state is at ``now_ns`` [ns]; None when it may be
        (then call :meth:`accept`).
        """
        u = np.asarray(inputs, float).reshape(-1, 3)
        peak = float(np.linalg.norm(u, axis=1).max(initial=0.0))
        if peak > self.u_max * (1.0 + LIMIT_TOL):
            return f'acceleration {peak:.6g} m/s^2 above the limit u_max = {self.u_max:g} m/s^2'
        if len(u) > 1 and step_ns != self.dt_ns:
            return f'plan step {step_ns * 1e-9:.9g} s (the control period is {self.dt_ns * 1e-9:g} s)'
        if self.lockstep:
            return None
        if stamp_ns == 0:
            return 'unstamped (stamp 0)'
        if stamp_ns % self.dt_ns:
            sec, nsec = divmod(stamp_ns, 1_000_000_000)
            return f'stamp {sec}.{nsec:09d} s not on the control grid (k x {self.dt_ns * 1e-9:g} s, to the nanosecond)'
        if stamp_ns - now_ns > self.max_ahead_ns:
            return f'stamp {stamp_ns * 1e-9:.3f} s is {(stamp_ns - now_ns) * 1e-9:.3f} s ahead of the drone\'s time'
        if self.last is not None:
            last_ns, first = self.last
            if stamp_ns < last_ns:
                return f'stamp {stamp_ns * 1e-9:.3f} s older than the last accepted command ({last_ns * 1e-9:.3f} s)'
            if stamp_ns == last_ns and not np.allclose(u[0], first, rtol=0.0, atol=1e-9):
                return f'a second command for t = {stamp_ns * 1e-9:.3f} s with another input'
        return None

    def accept(self, stamp_ns: int, inputs: np.ndarray) -> None:
        """Remember a command that passed :meth:`foreign` as the last accepted one."""
        if not self.lockstep:
            self.last = (int(stamp_ns), np.asarray(inputs, float).reshape(-1, 3)[0].copy())
