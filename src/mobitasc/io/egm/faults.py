"""Faults of the EGM link: datagrams lost on their way, on the robot's clock.

The settings are the scenario's (``faults.egm_packet_loss``, ``faults.egm_outage``:
:class:`mobitasc.sim.faults.LinkFault`); the robot side's server asks :class:`LinkFaultInjector`
for each datagram whether it goes through.
"""

from __future__ import annotations

import typing

import numpy as np

if typing.TYPE_CHECKING:
    from mobitasc.sim.faults import FaultsConfig


class LinkFaultInjector:
    """Loses the datagrams that the enabled link faults lose; used by the robot side's server.

    Picklable until :meth:`reset` (it travels to the robot's process). Each direction draws from its
    own stream after the world's and the :class:`FaultInjector`'s (spawn key 7), one draw per
    datagram: what the robot sends is lost alike in every run of a seed (one ``EgmRobot`` a cycle,
    its side records fixed by the simulation); what it receives, as far as UDP timing repeats.
    ``config`` is the scenario's fault settings; only their link kinds are read.
    """

    def __init__(self, config: FaultsConfig, seed: int):
        self.active = [getattr(config, kind) for kind in config.link()]
        self._seed = np.random.SeedSequence(seed, spawn_key=(7,))
        self.counts: dict[str, int] = {}

    def reset(self) -> None:
        self._rng = dict(zip(("to_robot", "to_controller"), (np.random.default_rng(s) for s in self._seed.spawn(2))))
        self.counts = {fault.KIND: 0 for fault in self.active}

    def lose(self, direction: str, channel: str, t: float, contact_time: float | None) -> str | None:
        """The kind that loses a datagram going ``direction`` on ``channel`` ("egm" or "side") at
        robot time ``t``, or None when it goes through."""
        for fault in self.active:
            if fault.direction not in ("both", direction) or (channel == "side" and fault.KIND != "egm_outage"):
                continue
            origin = 0.0 if fault.trigger == "time" else contact_time
            if origin is None or not origin + fault.start <= t < origin + fault.start + fault.duration:
                continue
            if self._rng[direction].random() < fault.magnitude:
                self.counts[fault.KIND] += 1
                return fault.KIND
        return None
