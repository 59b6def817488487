"""Where each pendubot stream lives on the bus: ``dexray/<rig>/<device>/<stream>``."""

from __future__ import annotations

from dataclasses import dataclass

from dexray.cluster.bus import RigKeys, key


@dataclass(frozen=True)
class PendubotKeys(RigKeys):
    """Keys of one pendubot rig; several rigs can share a bus under different names."""

    rig: str = "pendubot"

    @property
    def state(self) -> str:  # EncoderState, at the plant rate
        return key(self.rig, "plant", "state")

    @property
    def status(self) -> str:  # MotorStatus, at the status rate and on every watchdog change
        return key(self.rig, "plant", "status")

    @property
    def command(self) -> str:  # Command, at the controller rate
        return key(self.rig, "controller", "command")

    @property
    def target(self) -> str:  # Target (degrees), when the operator changes it (and repeated)
        return key(self.rig, "operator", "target")

    @property
    def push(self) -> str:  # Push, on request
        return key(self.rig, "operator", "push")
