"""``runs.csv``, a study's table: one row per run, its columns, and how it is written.

Each finished run is appended as one line (one ``write`` of the whole line, flushed and
fsync'd), so a killed study loses at most the runs in flight; at the end the table is
rewritten sorted by operator and guidance (temporary file + rename), so the same seed gives
the same table whatever the order the runs finished in, timings aside.
"""

from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path


#: runs.csv's columns: the key, the operator's parameters, the run's result.
KEY = ("operator", "guidance", "seed")
PARAMETERS = ("intended_n", "intended_alpha", "compliance", "yield_time_s", "hand_dx_m", "hand_dy_m", "hand_dz_m",
              "hand_rx_rad", "hand_ry_rad", "hand_rz_rad", "stiffness_trans", "stiffness_rot", "damping_trans",
              "damping_rot", "tremor_amplitude_n", "tremor_frequency_hz", "reaction_delay_s",
              "tracker_position_noise_m", "tracker_rotation_noise_rad", "tracker_latency_frames",
              "stitch_dx_m", "stitch_dy_m", "stitch_dz_m", "stitch_yaw_deg", "stitch_radius_scale",
              "needle_dx_m", "needle_dy_m", "needle_dz_m", "needle_droll_deg", "needle_dpitch_deg", "needle_dyaw_deg",
              "rcm_dx_m", "rcm_dy_m", "rcm_dz_m", "rcm_droll_deg", "rcm_dpitch_deg", "rcm_dyaw_deg")
RESULTS = ("outcome", "outcome_reason", "error", "feasible_fraction", "grasp_n", "grasp_alpha", "grasp_time_s",
           "saturated_joints", "stitch_progress_final", "min_joint_margin", "peak_joint_speed_normalized",
           "min_tov_manipulability", "max_tip_error_m", "peak_guidance_force_n", "wall_time_s")
COLUMNS = KEY + PARAMETERS + RESULTS
#: Columns that vary from run to run of the same seed (left out of "same table" comparisons).
TIMING_COLUMNS = ("wall_time_s",)


def result_fields(summary: dict) -> dict:
    """The runs.csv result fields of one run's summary.

    ``min_joint_margin`` is the smallest of the per-joint margins (fraction of the
    range) during the stitch, ``peak_joint_speed_normalized`` the largest per-joint
    peak speed (fraction of the range per second); None where the run never stitched.
    ``saturated_joints``: the joints held at a limit while the stitch executor commanded the
    PSM (``"4 5"``; empty: none, or no stitch). ``feasible_fraction`` is the study's (its scene's
    share of the manifold that keeps the stitch inside the limits), not the summary's.
    """
    margin = summary.get("min_joint_margin_fraction")
    speed = summary.get("peak_joint_speed_normalized")
    z = summary.get("grasp_z")
    return {
        "outcome": summary["outcome"],
        "outcome_reason": summary.get("outcome_reason"),
        "error": None,
        "feasible_fraction": None,
        "grasp_n": None if z is None else z[0],
        "grasp_alpha": None if z is None else z[1],
        "grasp_time_s": summary.get("grasp_time_s"),
        "saturated_joints": " ".join(str(j) for j in summary.get("saturated_joints") or []) or None,
        "stitch_progress_final": summary.get("stitch_progress_final"),
        "min_joint_margin": None if margin is None else min(margin),
        "peak_joint_speed_normalized": None if speed is None else max(speed),
        "min_tov_manipulability": summary.get("min_tov_manipulability"),
        "max_tip_error_m": summary.get("max_tip_error_m"),
        "peak_guidance_force_n": summary.get("peak_guidance_force_n"),
        "wall_time_s": summary.get("wall_time_s"),
    }


def error_fields(err: BaseException | str, wall: float | None) -> dict:
    """The runs.csv result fields of a run that failed: ``outcome = error``, the error in one line."""
    text = err if isinstance(err, str) else f"{type(err).__name__}: {err}"
    line = " ".join(str(text).split())[:500]
    fields = {name: None for name in RESULTS}
    fields.update(outcome="error", error=line, wall_time_s=wall)
    return fields


def _cell(value) -> str:
    """A runs.csv cell: empty for a missing or non-finite value, ``true``/``false``, a float's repr."""
    if value is None or isinstance(value, bool):
        return "" if value is None else str(value).lower()
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    return str(value)


def _line(row: dict) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([_cell(row.get(c)) for c in COLUMNS])
    return buf.getvalue()


def _parse(raw: dict) -> dict:
    row = {}
    for name in COLUMNS:
        text = raw.get(name, "")
        if name in ("operator", "seed", "tracker_latency_frames"):
            row[name] = int(text)
        elif name == "guidance":
            row[name] = text == "true"
        elif name in ("outcome", "outcome_reason", "error", "saturated_joints"):
            row[name] = text or None
        else:
            row[name] = float(text) if text else None
    return row


class RunTable:
    """``runs.csv``: read (dropping a half-written last line), appended line by line, sorted at the end."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.rows: list[dict] = []
        if self.path.exists():
            text = self.path.read_text()
            if text and not text.endswith("\n"):  # a line cut short by a crash: not a run
                text = text[:text.rfind("\n") + 1]
                self._rewrite_text(text)
            reader = csv.DictReader(io.StringIO(text))
            if text and tuple(reader.fieldnames or ()) != COLUMNS:
                raise ValueError(f"{self.path} is not a runs table of this version (its columns differ); "
                                 "choose another --out")
            try:
                self.rows = [_parse(r) for r in reader]
            except (TypeError, ValueError) as err:
                raise ValueError(f"{self.path} holds a malformed row ({err}); choose another --out") from err
        if not self.rows and not (self.path.exists() and self.path.stat().st_size):
            self._rewrite_text(",".join(COLUMNS) + "\n")

    def keys(self) -> set:
        return {(r["operator"], r["guidance"], r["seed"]) for r in self.rows}

    def append(self, row: dict) -> None:
        """Appends one run: the whole line in one write, flushed to disk."""
        data = _line(row).encode()
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)
        try:
            os.write(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        self.rows.append(row)

    def drop(self, keys: set) -> None:
        self.rows = [r for r in self.rows if (r["operator"], r["guidance"], r["seed"]) not in keys]
        self.sort()

    def sort(self) -> None:
        """Rewrites the table sorted by operator, then unguided before guided (atomically)."""
        self.rows.sort(key=lambda r: (r["operator"], r["guidance"], r["seed"]))
        text = ",".join(COLUMNS) + "\n" + "".join(_line(r) for r in self.rows)
        if not self.path.exists() or self.path.read_text() != text:
            self._rewrite_text(text)

    def _rewrite_text(self, text: str) -> None:
        atomic_write(self.path, text)


def atomic_write(path: Path, data: str | bytes) -> None:
    """Writes ``path`` whole or not at all: a temporary file beside it, fsync'd, then renamed."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as f:
        f.write(data.encode() if isinstance(data, str) else data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


__all__ = ["COLUMNS", "KEY", "PARAMETERS", "RESULTS", "TIMING_COLUMNS", "RunTable", "atomic_write", "error_fields",
           "result_fields"]
