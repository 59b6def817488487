"""Angle and command traces of a pendubot rig run, read back from its MCAP recording."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from dexray.actors.envs.pendubot_dynamics import wrap_angle
from dexray.actors.hardware.pendubot_keys import PendubotKeys
from dexray.cluster.recorder import read_channel


def plot_hil_recording(
    mcap_path: str | os.PathLike, out_png: str | os.PathLike, rig: str = "pendubot"
) -> Path:
    """θ1 against its target, link 2's angle from vertical, and the command u, over the run (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dexray.cluster.rundir import atomic_path

    keys = PendubotKeys(rig)
    state = read_channel(mcap_path, keys.state)
    command = read_channel(mcap_path, keys.command)
    t0 = state["stamp_ns"][0]
    ts = (state["stamp_ns"] - t0) * 1e-9
    tc = (command["stamp_ns"] - t0) * 1e-9
    try:
        push_t = (read_channel(mcap_path, keys.push)["stamp_ns"] - t0) * 1e-9
    except Exception:  # a run without a push has no such channel
        push_t = np.zeros(0)

    fig, axes = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    axes[0].plot(ts, wrap_angle(state["theta1"]), lw=0.8, label="θ1 (measured)")
    axes[0].step(tc, command["target_rad"], where="post", color="k", ls="--", lw=0.8, label="target τ")
    axes[0].set_ylabel("θ1 [rad]")
    axes[1].plot(ts, wrap_angle(state["theta1"] + state["theta2"]), lw=0.8, color="tab:orange")
    axes[1].set_ylabel("θ1 + θ2 [rad]")
    axes[2].plot(tc, command["u"], lw=0.6, color="tab:green")
    axes[2].set_ylabel("u = θ̈1 [rad/s²]")
    axes[2].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        for t in push_t:
            ax.axvline(t, color="tab:red", ls=":", lw=1.0)
    axes[0].legend(loc="upper right")
    fig.suptitle("Pendubot on the simulated LW-RCP rig (dotted red: push on link 2)")
    fig.tight_layout()
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return Path(out_png)
