"""Rig recordings as store artefacts: MCAP channels (Foxglove) and a one-row-per-sample table.

Topics follow ros2_control naming: ``/rig/command/duty``, ``/rig/load_cell/force``,
``/rig/actuator/state``, ``/rig/controller/state`` (closed loop only) and ``/rig/events``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from workbench.rig.base import CHANNEL_UNITS, Recording

#: Which recording columns go on which topic.
TOPICS: dict[str, tuple[str, ...]] = {
    "/rig/command/duty": ("duty",),
    "/rig/load_cell/force": ("force_n",),
    "/rig/actuator/state": ("pressure_a_pa", "pressure_b_pa", "current_a", "speed_rad_s",
                            "position_m", "supply_power_w"),
    "/rig/controller/state": ("setpoint_n", "duty_unsat"),
}

EXTRA_UNITS = {"setpoint_n": "N", "duty_unsat": "1", "t_ns": "ns", "k": "1"}


def units_of(columns) -> dict[str, str]:
    return {c: (CHANNEL_UNITS | EXTRA_UNITS).get(c, "") for c in columns}


def t_ns_of(t_s: np.ndarray, t0_ns: int = 0) -> np.ndarray:
    """Canonical int64 nanoseconds from float seconds (rounded, not truncated)."""
    return t0_ns + np.rint(np.asarray(t_s, dtype=float) * 1e9).astype(np.int64)


def recording_table(rec: Recording, *, t0_ns: int = 0, extra: dict[str, Any] | None = None) -> pd.DataFrame:
    """One row per sample: ``t_ns`` first, then ``k`` and every channel the recording has."""
    cols = {"t_ns": t_ns_of(rec["t_s"], t0_ns)}
    for name, values in rec.columns.items():
        cols[name] = np.asarray(values)
    for name, value in (extra or {}).items():
        cols[name] = np.full(len(rec), value) if np.isscalar(value) else np.asarray(value)
    return pd.DataFrame(cols)


#: The message type (MCAP schema name) of each topic: channels of one type share one schema.
MESSAGE_TYPES = {
    "/rig/command/duty": "workbench_msgs/msg/DutyCommand",
    "/rig/load_cell/force": "workbench_msgs/msg/Force",
    "/rig/actuator/state": "workbench_msgs/msg/ActuatorState",
    "/rig/controller/state": "workbench_msgs/msg/ControllerState",
    "/rig/events": "workbench_msgs/msg/Event",
}


def write_recording(writer, rec: Recording, *, t0_ns: int = 0, prefix: str = "", rig_id: str = "",
                    progress=None) -> int:
    """Write a recording's channels to an open MCAP recorder, a channel at a time; returns the message count.

    ``t0_ns``: the acquisition clock (epoch ns) at sample 0, so the MCAP log times are absolute.
    ``prefix`` namespaces the topics (``/qft/30kN/rig/load_cell/force``) when one file holds
    several runs; ``rig_id`` goes into every channel's metadata, with the units. Adds a Foxglove
    plot tab (force and set-point, duty) for the run.
    """
    t_ns = t_ns_of(rec["t_s"], t0_ns)
    total = len(t_ns)
    n = 0
    meta = {"rig_id": str(rig_id)}
    for topic, cols in TOPICS.items():
        present = [c for c in cols if c in rec.columns]
        if present:
            n += writer.write_columns(prefix + topic, t_ns, {c: np.asarray(rec[c], dtype=float) for c in present},
                                      message_type=MESSAGE_TYPES[topic], units=units_of(present), metadata=meta)
    for ev in rec.events:
        k = int(ev.get("k", 0))
        t = int(t_ns[min(k, total - 1)]) if total else t0_ns
        writer.write(prefix + "/rig/events", t, {"kind": str(ev.get("kind", "")),
                                                  "detail": str(ev.get("detail", "")), "k": k},
                     message_type=MESSAGE_TYPES["/rig/events"])
        n += 1
    force = [prefix + "/rig/load_cell/force.force_n"]
    if "setpoint_n" in rec.columns:
        force.append(prefix + "/rig/controller/state.setpoint_n")
    writer.add_plot(prefix.strip("/") or "rig", [force, [prefix + "/rig/command/duty.duty"]])
    if progress is not None:
        progress(total, total)
    return n


def table_to_recording(df: pd.DataFrame) -> Recording:
    """The inverse of :func:`recording_table` (for the replay rig)."""
    names = [c for c in df.columns if c in CHANNEL_UNITS or c == "k"]
    cols = {c: df[c].to_numpy(dtype=np.int64 if c == "k" else float) for c in names}
    if "k" not in cols:
        cols["k"] = np.arange(len(df), dtype=np.int64)
    return Recording(columns=cols)


def mcap_table(data, prefix: str = "") -> pd.DataFrame:
    """Join the rig topics of a read MCAP (``workbench.datasets.McapData``) back into one table."""
    from workbench.pipelines.errors import PipelineError

    force_topic = prefix + "/rig/load_cell/force"
    if force_topic not in data.channels:
        raise PipelineError(f"{data.path}: no {force_topic} channel; topics are {sorted(data.channels)}")
    df = data.channels[force_topic][["t_ns", "force_n"]].copy()
    for topic, cols in TOPICS.items():
        ch = data.channels.get(prefix + topic)
        if ch is None or topic == "/rig/load_cell/force":
            continue
        keep = ["t_ns", *[c for c in cols if c in ch.columns]]
        df = df.merge(ch[keep], on="t_ns", how="left", validate="one_to_one")
    df = df.sort_values("t_ns").reset_index(drop=True)
    df["t_s"] = (df["t_ns"] - df["t_ns"].iloc[0]) / 1e9
    df["k"] = np.arange(len(df), dtype=np.int64)
    return df
