"""A run's figures drawn in processes started before its simulation.

Drawing a run's figures costs more than writing its files: importing matplotlib alone takes
a good part of a second, and ``joints.png`` (six panels) as much as the four others together.
:class:`FigureWorkers` forks its processes when the run starts: each imports matplotlib on the
other core while the simulation runs, then waits for the run's summary and logs, draws its
share of :data:`~drake_suture.results.plots.FIGURE_NAMES` into the run's folder and answers
with the paths. The run's own process meanwhile writes its other files and then only waits.

Where ``fork`` does not exist, on a single core, in a daemonic process, with a Meshcat (its
server's threads must not be forked), or if a worker cannot start, fails, dies or takes more
than :data:`TIMEOUT`, the figures are drawn in the run's process: a figure is never lost to
the workers. The workers ignore SIGINT (the run's process handles the interrupt and stops
them) and end when the run's process closes their pipe or exits.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.connection
import os
import signal
import traceback
from pathlib import Path

from drake_suture.results.plots import FIGURE_NAMES, write_figures

#: Set to ``0``, the figures are drawn in the run's process (``benchmarks/process.py`` compares the two).
ENV = "DRAKE_SUTURE_FIGURE_WORKERS"
#: How long the run's process waits for a worker's figures [s] before drawing them itself.
TIMEOUT = 120.0
#: The figures each worker draws: ``joints.png`` alone, the rest together (about equal costs).
SHARES = (("joints.png",), tuple(name for name in FIGURE_NAMES if name != "joints.png"))


def _worker(conn, share, others) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the run's process handles an interrupt
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    for other in others:  # (the earlier workers' pipes, inherited: each must see its own EOF)
        other.close()
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot  # noqa: F401  (the import is the point: before the run's data comes)
    except Exception:  # (then the draw below fails and says so; the run's process draws instead)
        pass
    try:
        job = conn.recv()
    except (EOFError, OSError):
        return  # the run ended without figures
    try:
        paths = write_figures(*job, only=share)
        conn.send(("ok", [str(p) for p in paths]))
    except BaseException:
        conn.send(("error", traceback.format_exc()))
    finally:
        conn.close()


class FigureWorkers:
    """Figure processes for one run (see the module docstring): :meth:`start` before the
    simulation, :meth:`submit` and :meth:`collect` after it, :meth:`close` in any case."""

    def __init__(self):
        self._workers = []  # (process, connection, share)
        self._job, self._sent = None, []

    @classmethod
    def start(cls) -> "FigureWorkers":
        workers = cls()
        if ((os.cpu_count() or 1) < 2 or "fork" not in multiprocessing.get_all_start_methods()
                or os.environ.get(ENV) == "0"):
            return workers  # (draw() then draws in this process)
        if multiprocessing.current_process().daemon:
            return workers  # (a daemonic process may not have children)
        context = multiprocessing.get_context("fork")
        for share in SHARES:
            try:
                parent, child = context.Pipe()
                others = [conn for _, conn, _ in workers._workers]
                process = context.Process(target=_worker, args=(child, share, others), daemon=True,
                                          name=f"figures:{','.join(share)}")
                process.start()
                child.close()
            except Exception:
                break  # (no process to be had: the rest are drawn here)
            workers._workers.append((process, parent, share))
        return workers

    def submit(self, summary: dict, logs: dict, scenario, out_dir: Path) -> None:
        """Hands the run's data to the workers, which start drawing; :meth:`collect` waits for them."""
        self._job = (summary, logs, scenario, Path(out_dir))
        self._sent = []
        for process, conn, share in self._workers:
            try:
                conn.send(self._job)
            except Exception:
                continue  # (its share is drawn here by collect())
            self._sent.append((process, conn, share))

    def collect(self) -> list[Path]:
        """The figures' paths once drawn, in :data:`FIGURE_NAMES`' order: the shares no worker took, or
        whose worker failed or died, are drawn in this process (a failure then raises here)."""
        summary, logs, scenario, out_dir = self._job
        left = set(FIGURE_NAMES).difference(*(share for _, _, share in self._sent))
        paths = write_figures(summary, logs, scenario, out_dir, only=left) if left else []
        for process, conn, share in self._sent:
            answer = None
            try:  # (a worker that dies or hangs leaves its share to this process)
                if conn in multiprocessing.connection.wait([conn, process.sentinel], timeout=TIMEOUT) or conn.poll():
                    answer = conn.recv()
            except (EOFError, OSError):
                pass
            if answer is not None and answer[0] == "ok":
                paths += [Path(p) for p in answer[1]]
            else:
                paths += write_figures(summary, logs, scenario, out_dir, only=share)
        self.close()
        order = {name: k for k, name in enumerate(FIGURE_NAMES)}
        return sorted(paths, key=lambda p: order.get(p.name, len(order)))

    def close(self) -> None:
        """Stops the workers (a run that ends before its figures, or after them)."""
        for process, conn, _ in self._workers:
            conn.close()
            process.join(timeout=1.0)
            if process.is_alive():
                process.terminate()
                process.join(timeout=1.0)
        self._workers = []


__all__ = ["ENV", "FigureWorkers", "SHARES"]
