"""Throughput of the parameter-variation grid with one and two local worker processes.

How many designs x scenarios per second does ``run_grid`` evaluate, and how much does a
second worker add? The same grid (the Spivey study's six variables at five levels: 15,625
designs on its three default scenarios) runs with ``n_jobs=1`` (in this process) and
``n_jobs=2`` (loky workers, started beforehand), alternating, ``--repeats`` times each.
Targets: >= 20,000 designs x scenarios per second per core, and >= 1.8 times the one-worker
rate with two.

``--dask`` adds a dask.distributed LocalCluster of two single-threaded worker processes to
the alternation (target: within 15 % of loky's two-worker rate, and the same table bit for
bit as loky with one and two workers), then runs the 10^6-design grid (the six variables at
10 levels) on it and projects, from the measured rate per core, the time of the 12-variable
5-level grid (5^12 = 2.4e8 designs) on 64 cores. It also times one chunk on a fresh worker
before and after its heap thresholds are settled (truckride.search.workerheap).
``docs/cluster.md`` explains cluster runs.

BLAS is limited to one thread (set before NumPy loads) so that one worker is one core.
Other processes on the machine depress the numbers: every run records the load average
and the cores other processes kept busy, and the summary uses each configuration's fastest
run. Work per CPU second (main process and workers) shows the parallel overhead whatever the
load.

The ceiling for two cores is measured beside it: the same chunks evaluated by one worker,
then by two started at the same instant, with no files, assembly or saving.

A larger grid (the six variables at one more level) and a study-sized one (10 levels: 10^6
designs, ``--large-repeats`` pairs) run with one and two workers too: their fixed costs weigh
less, the second's not at all.

Writes ``results/benchmarks/grid.md`` and ``grid.csv``. ``--quick``: 3 levels, one repeat, a
4,096-design "large" grid, written under ``results/_scratch/benchmarks``.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import datetime as _dt  # noqa: E402
import platform  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from truckride.problem.design import DEFAULT_SCENARIOS, DesignProblem, default_variables  # noqa: E402
from truckride.search.grid import grid_designs, run_grid  # noqa: E402
from truckride.provenance import git_revision, provenance, write_json  # noqa: E402
from truckride.physics.vehicle import Vehicle  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
VARIABLES = ("seat.stiffness", "seat.damping",
             "cab.front_mount.stiffness", "cab.rear_mount.stiffness",
             "fifth_wheel.stiffness", "fifth_wheel.damping")
TARGET_PER_CORE = 20000.0
TARGET_SPEEDUP = 1.8
TARGET_DASK = 0.85
#: The grid a user would run: 12 variables at 5 levels, on 64 cores.
PROJECTED_DESIGNS, PROJECTED_CORES = 5 ** 12, 64


def _shutdown_workers():
    from joblib.externals.loky import get_reusable_executor
    get_reusable_executor().shutdown(wait=True)


def _stat_fields(path: str) -> tuple[int, int] | None:
    """(parent pid, user + system CPU ticks) from a Linux ``/proc/.../stat`` file, or None if gone."""
    try:
        with open(path) as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return int(fields[1]), int(fields[11]) + int(fields[12])


def _proc_stats() -> dict[int, tuple[int, int]]:
    """pid -> (parent pid, user + system CPU ticks) of every process."""
    stats = ((int(e.name), _stat_fields(f"/proc/{e.name}/stat")) for e in os.scandir("/proc") if e.name.isdigit())
    return {pid: st for pid, st in stats if st is not None}


def _machine_busy_ticks() -> int:
    """CPU ticks the machine has spent busy (Linux /proc/stat, less idle and iowait)."""
    with open("/proc/stat") as f:
        ticks = [int(v) for v in f.readline().split()[1:9]]
    return sum(ticks) - ticks[3] - ticks[4]


def _thread_ticks(pid: int) -> dict[int, int]:
    """tid -> user + system CPU ticks of each live thread of ``pid``."""
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return {}
    stats = ((int(t), _stat_fields(f"/proc/{pid}/task/{t}/stat")) for t in tids)
    return {tid: st[1] for tid, st in stats if st is not None}


def _process_ticks() -> dict[int, tuple[int, dict[int, int]]]:
    """pid -> (ticks of the process, ticks by thread) for this process and its descendants."""
    stats = _proc_stats()
    pids, frontier = {os.getpid()}, {os.getpid()}
    while frontier:
        frontier = {p for p, (ppid, _) in stats.items() if ppid in frontier}
        pids |= frontier
    return {p: (stats[p][1], _thread_ticks(p)) for p in pids if p in stats}


def _cpu_split(before, after) -> dict[str, float]:
    """CPU seconds of a run by role, from two :func:`_process_ticks`.

    In this process: its main thread (``run_grid`` itself), the dask event loop ("IO loop":
    client, scheduler and nannies of a LocalCluster), and its other threads (joblib's result
    threads, the file writer). In each worker: its busiest thread (the chunks' evaluation) and
    the rest (dask's worker event loop, loky's queue threads). Processes that began or ended
    during the run (git) count in no role."""
    hz = os.sysconf("SC_CLK_TCK")
    me = os.getpid()
    names = {t.native_id: t.name for t in threading.enumerate()}
    split = dict.fromkeys(("main_thread", "main_event_loop", "main_other", "workers_compute", "workers_other"), 0.0)
    for pid, (total1, threads1) in after.items():
        if pid not in before:
            continue
        total0, threads0 = before[pid]
        delta = {t: (v - threads0.get(t, 0)) / hz for t, v in threads1.items()}
        total = (total1 - total0) / hz
        if pid == me:
            split["main_thread"] += delta.get(me, 0.0)
            loop = sum(v for t, v in delta.items() if names.get(t) == "IO loop")
            split["main_event_loop"] += loop
            split["main_other"] += max(0.0, total - delta.get(me, 0.0) - loop)
        elif delta:
            busiest = max(delta.values())
            split["workers_compute"] += busiest
            split["workers_other"] += max(0.0, total - busiest)
    return split


def _run(problem, levels, n_jobs, out, label, client=None, table_format="npz"):
    # Each run starts with the earlier runs' files on disk, so that the kernel does not write
    # them back during this one (its flusher threads would take cores from this run's workers).
    os.sync()
    load0 = os.getloadavg()
    busy0, ticks0 = _machine_busy_ticks(), _process_ticks()
    t0 = time.perf_counter()
    res = run_grid(problem, out, levels=levels, n_jobs=n_jobs, client=client, progress=False, restart=True,
                   table_format=table_format)
    wall = time.perf_counter() - t0
    busy1, ticks1 = _machine_busy_ticks(), _process_ticks()
    load1 = os.getloadavg()
    hz = os.sysconf("SC_CLK_TCK")
    # CPU seconds of this run's processes, and cores kept busy by everything else meanwhile.
    mine = sum(t for t, _ in ticks1.values()) - sum(t for t, _ in ticks0.values())
    cpu_s = mine / hz
    others = max(0.0, ((busy1 - busy0) - mine) / hz / wall)
    work = res.n_designs * len(problem.scenarios)
    row = {"run": label, "n_jobs": n_jobs, "backend": res.backend, "table": table_format,
           "designs": res.n_designs, "scenarios": len(problem.scenarios),
           "chunks": res.chunks_evaluated, "chunks_written_by_workers": res.chunks_written_by_workers,
           "chunk_size": res.chunk_size,
           "wall_s": wall, "evaluate_s": res.timings["evaluate_s"], "cpu_s": cpu_s,
           "rate": work / wall, "rate_evaluate": work / res.timings["evaluate_s"],
           "rate_per_cpu_s": work / cpu_s if cpu_s > 0 else float("nan"),
           "other_cores_busy": others, "load1_before": load0[0], "load1_after": load1[0],
           **{f"cpu_{k}_s": v for k, v in _cpu_split(ticks0, ticks1).items()},
           **{f"{k}": v for k, v in res.timings.items()}}
    print(f"{label:>10} {res.backend} x{res.workers} ({table_format}): {row['rate']:8.0f} designs x scenarios/s "
          f"(evaluation phase {row['rate_evaluate']:.0f}/s, {row['rate_per_cpu_s']:.0f} per CPU second); "
          f"other processes kept {others:.2f} cores busy; load {load0[0]:.2f} -> {load1[0]:.2f}", flush=True)
    return row, res.table


def _evaluate_blocks(shared, blocks, start_at: float) -> float:
    """Seconds to evaluate ``blocks`` of designs, from ``start_at`` (epoch seconds) on, so that
    two workers start together; a warm-up block first."""
    problem = shared.get()
    problem.evaluate_batch(blocks[0][:10])
    while time.time() < start_at:
        pass
    t0 = time.perf_counter()
    for X in blocks:
        problem.evaluate_batch(X)
    return time.perf_counter() - t0


#: Steps of :func:`_integer_loop`: about half a second here, like the evaluation it is set against.
INTEGER_LOOP_STEPS = 4_000_000


def _integer_loop(start_at: float) -> float:
    """Seconds of a loop of integer arithmetic that touches no memory beyond a few registers'
    worth, from ``start_at`` (epoch seconds) on: on two cores at once it can lose speed only to
    the machine (cores shared with other guests, clock), never to caches or memory bandwidth."""
    while time.time() < start_at:
        pass
    t0, x = time.perf_counter(), 0
    for _ in range(INTEGER_LOOP_STEPS):
        x = (x * 1103515245 + 12345) & 0xFFFFFFFF
    return time.perf_counter() - t0


def _against_loop(evaluation: float, loop: float) -> str:
    """The evaluation's two-core speed-up read against the integer loop's."""
    if evaluation >= 0.97 * loop:
        return (f"the evaluation's {evaluation:.2f}x is within 3 % of it (or above): the machine's limit, not a "
                "contention of the evaluation's own for caches or memory.")
    return (f"the evaluation's {evaluation:.2f}x is {evaluation / loop:.2f} of it: the rest is the evaluation's "
            "own contention for caches or memory, or this run's noise.")


def _compute_ceiling(problem, levels: int, chunk_size: int, repeats: int) -> pd.DataFrame:
    """What two cores give for the evaluation alone: the grid's chunks evaluated by one loky
    worker, then split between two started at the same instant, without files, assembly or
    saving. The ratio bounds what any grid machinery can reach here."""
    import joblib
    from truckride.runlock import loky_config
    from truckride.search.grid import SharedProblem, grid_designs
    X = grid_designs(problem, levels=levels)[problem.names].to_numpy(dtype=float)
    blocks = [X[lo:lo + chunk_size] for lo in range(0, len(X), chunk_size)]
    shared = SharedProblem(problem)
    rows = []
    with joblib.parallel_config(backend="loky", n_jobs=2, inner_max_num_threads=1, **loky_config()):
        parallel = joblib.Parallel(batch_size=1)
        for rep in range(repeats):
            # One worker alone, then two: both in worker processes, so they differ only in
            # how many cores work at once.
            one = parallel(joblib.delayed(_evaluate_blocks)(shared, blocks, 0.0) for _ in range(1))[0]
            # 0.3 s ahead: both tasks reach their workers before the start.
            two = parallel(joblib.delayed(_evaluate_blocks)(shared, blocks[i::2], time.time() + 0.3) for i in range(2))
            # The same for a loop that needs nothing from caches or memory: what the machine
            # itself gives two processes at once.
            loop_one = parallel(joblib.delayed(_integer_loop)(time.time() + 0.3) for _ in range(1))[0]
            loop_two = parallel(joblib.delayed(_integer_loop)(time.time() + 0.3) for _ in range(2))
            rows.append({"repeat": rep + 1, "one_process_s": one, "two_processes_s": max(two),
                         "loop_one_s": loop_one, "loop_two_s": max(loop_two)})
            print(f"  ceiling {rep + 1}: one process {one:.3f} s, two at once {max(two):.3f} s; integer loop "
                  f"{2 * loop_one / max(loop_two):.2f}x", flush=True)
    return pd.DataFrame(rows)


class _cluster:
    """A dask LocalCluster of ``workers`` single-threaded processes and its Client (or None when
    not asked for)."""

    def __init__(self, wanted: bool, workers: int = 2):
        self.wanted, self.workers = wanted, workers
        self.cluster = self.client = None

    def __enter__(self):
        if not self.wanted:
            return None
        import distributed
        self.cluster = distributed.LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                                dashboard_address=None)
        self.client = distributed.Client(self.cluster)
        return self.client

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
            self.cluster.close()


def _on_fresh_cluster(problem, run, workers: int = 2):
    """``run(client)`` on a LocalCluster started for it and warmed up on a small grid (imports
    and kernels loaded in its workers), then closed: an idle cluster beside the loky runs keeps
    waking its five processes, which takes time from two loky workers but not from one."""
    with _cluster(True, workers) as client, tempfile.TemporaryDirectory(prefix="benchmark_grid-warm-") as warm:
        run_grid(problem, warm, levels=3, client=client, progress=False, restart=True)
        return run(client)


def _heap_effect(problem, X) -> dict:
    """One chunk's evaluation on a fresh LocalCluster worker: fastest of 5, with its minor page
    faults, as the nanny starts the worker (``MALLOC_TRIM_THRESHOLD_`` fixes glibc's
    thresholds) and after ``settle_heap_thresholds`` (truckride.search.workerheap), which
    ``run_grid``'s chunks call."""
    def measure():
        import resource
        from truckride.search.workerheap import settle_heap_thresholds
        problem.evaluate_batch(X[:10])

        def fastest():
            runs = []
            for _ in range(5):
                f0, t0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt, time.perf_counter()
                problem.evaluate_batch(X)
                runs.append((time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0))
            return min(runs)
        (fixed_s, fixed_faults), settled = fastest(), settle_heap_thresholds()
        settled_s, settled_faults = fastest()
        return {"fixed_s": fixed_s, "fixed_faults": fixed_faults, "settled": settled,
                "settled_s": settled_s, "settled_faults": settled_faults}
    with _cluster(True) as client:
        return client.submit(measure, pure=False).result()


def _noop_chunk(start, X):
    """A task shaped like a chunk (its designs in, a small array out) that evaluates nothing."""
    return start, {"design": np.arange(start, start + len(X))}


def _dask_task_cost(X, tasks: int = 200) -> dict:
    """dask's own CPU per task on a fresh two-worker LocalCluster: ``tasks`` no-op tasks that
    carry a chunk's designs ``X``, kept in flight and gathered as ``run_grid`` keeps its chunks
    (``DASK_TASKS_PER_THREAD`` per worker thread); CPU seconds by role (:func:`_cpu_split`),
    per task, and the wall time per task."""
    import distributed
    from truckride.search.grid import DASK_TASKS_PER_THREAD

    def run(client, n):
        running, pending = distributed.as_completed(), iter(range(n))

        def submit_more():
            while running.count() < DASK_TASKS_PER_THREAD * 2 and (i := next(pending, None)) is not None:
                running.add(client.submit(_noop_chunk, i, X, pure=False))
        submit_more()
        for future in running:
            future.result()
            future.release()
            submit_more()

    with _cluster(True) as client:
        run(client, 20)  # connections and imports
        before, t0 = _process_ticks(), time.perf_counter()
        run(client, tasks)
        wall, after = time.perf_counter() - t0, _process_ticks()
        split = _cpu_split(before, after)  # while the event loop's thread is alive, to name it
    return {"tasks": tasks, "wall_ms": wall / tasks * 1e3, **{k: v / tasks * 1e3 for k, v in split.items()}}


def _worker_rss_mb(client) -> dict:
    def peak():
        # VmHWM, not getrusage's ru_maxrss: Linux keeps ru_maxrss across exec, so a worker
        # started from a large main process would report the main process's peak.
        with open("/proc/self/status") as f:
            return next(int(line.split()[1]) for line in f if line.startswith("VmHWM:")) / 1024
    return client.run(peak)


def _large_run(problem, client, out, levels: int) -> dict:
    """A levels^6 grid on the cluster: rate, memory, and the chunk files it leaves."""
    import resource
    row, res_table = _run(problem, levels, 2, out, "large", client)
    chunks = list((out / "chunks").glob("chunk-*.npz"))
    row.update(worker_peak_rss_mb=max(_worker_rss_mb(client).values()),
               main_peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
               chunk_files=len(chunks), chunk_mb=sum(p.stat().st_size for p in chunks) / 2**20,
               table_file="table.npz" if (out / "table.npz").exists() else "table.csv")
    return row


def _dask_lines(warm, best, large, study_size, heap, larger, larger_dask, task_cost) -> list[str]:
    dask = warm[(warm["backend"] == "dask") & (warm["n_jobs"] == 2)]
    dask_one = warm[(warm["backend"] == "dask") & (warm["n_jobs"] == 1)]
    out = ["", "## dask.distributed", ""]
    if heap is not None:
        out.append(f"- A dask worker's heap: one chunk ({heap['designs']} designs) evaluated in "
                   f"{heap['fixed_s'] * 1e3:.1f} ms with {heap['fixed_faults']} page faults as the nanny starts the "
                   f"worker (`MALLOC_TRIM_THRESHOLD_=65536`, which fixes glibc's mmap threshold at 128 KiB), "
                   f"{heap['settled_s'] * 1e3:.1f} ms with {heap['settled_faults']} once `run_grid`'s first chunk "
                   f"settles the thresholds (truckride.search.workerheap; settled: {heap['settled']}): "
                   f"{heap['fixed_s'] / heap['settled_s']:.2f}x. Fastest of 5 each, on a fresh worker.")
    if len(dask):
        ratio = dask["rate"].max() / best[2]
        out.append(f"- LocalCluster, 2 single-threaded worker processes: {dask['rate'].max():.0f} designs x "
                   f"scenarios / s at best, {ratio:.2f} of loky's two-worker rate (target >= {TARGET_DASK}: "
                   f"{'met' if ratio >= TARGET_DASK else 'NOT met'}). The workers wrote "
                   f"{int(dask['chunks_written_by_workers'].sum())} of {int(dask['chunks'].sum())} chunk files "
                   "themselves (they see this process's disk, docs/cluster.md); loky's workers write theirs too.")
    if task_cost is not None and len(dask):
        per_task = sum(v for k, v in task_cost.items() if k.startswith(("main_", "workers_")))
        chunks = dask["chunks"].median()
        out.append(f"- dask's own cost per task here: {per_task:.1f} ms of CPU ({task_cost['main_event_loop']:.1f} ms "
                   f"in this process's event loop, {task_cost['main_thread']:.1f} ms in its main thread, "
                   f"{task_cost['workers_compute'] + task_cost['workers_other']:.1f} ms in the workers), "
                   f"{task_cost['wall_ms']:.1f} ms of wall time, measured on {task_cost['tasks']} tasks that carry "
                   f"a chunk's designs and evaluate nothing, in flight and gathered as `run_grid` keeps its "
                   f"chunks. The first grid's {chunks:.0f} chunks so cost about {chunks * per_task / 1e3:.2f} CPU s, "
                   "on the two cores the workers need.")
    if len(dask_one):
        ratio_one = dask_one["rate"].max() / best[1]
        out.append(f"- A LocalCluster of one worker, against this process alone: {dask_one['rate'].max():.0f} "
                   f"designs x scenarios / s at best, {ratio_one:.2f} of its rate. The scheduler, the client "
                   "and the nannies then have the second core to themselves, as on a cluster, where they do not "
                   "share the workers' cores; the two-worker cluster's shortfall above is the share of the two "
                   "cores they take (CPU by role, below).")
    if len(larger_dask):
        ratio = larger_dask["rate"].max() / larger.loc[larger["n_jobs"] == 2, "rate"].max()
        out.append(f"- On the larger grid ({int(larger_dask['designs'].iloc[0]):,} designs, a run of about "
                   f"{larger_dask['wall_s'].min():.1f} s): {larger_dask['rate'].max():.0f} designs x scenarios / s "
                   f"at best, {ratio:.2f} of loky's two-worker rate (target >= {TARGET_DASK}: "
                   f"{'met' if ratio >= TARGET_DASK else 'NOT met'}).")
    if large is not None:
        loky_large = study_size.loc[study_size["n_jobs"] == 2, "rate"].max()
        out.append(f"- On the study-sized grid (above): {large['rate'] / loky_large:.2f} of loky's two-worker rate "
                   f"(target >= {TARGET_DASK}: {'met' if large['rate'] / loky_large >= TARGET_DASK else 'NOT met'}); "
                   "a task's scheduling costs a few milliseconds, a smaller share of a larger chunk.")
        per_core = large["rate"] / 2
        work = PROJECTED_DESIGNS * large["scenarios"]
        hours = work / (PROJECTED_CORES * per_core) / 3600
        out += [
            f"- Large grid: {large['designs']:,} designs x {large['scenarios']} scenarios on the LocalCluster in "
            f"{large['wall_s']:.1f} s ({large['rate']:.0f} designs x scenarios / s, {per_core:.0f} per core; "
            f"evaluation phase {large['rate_evaluate']:.0f} / s), {large['chunks']} chunks of {large['chunk_size']} "
            f"designs, {large['chunk_mb']:.0f} MiB of chunk files; time in set-up {large['setup_s']:.1f} s, "
            f"evaluation {large['evaluate_s']:.1f} s, assembly {large['assemble_s']:.1f} s, saving "
            f"{large['save_s']:.1f} s; peak memory {large['worker_peak_rss_mb']:.0f} MiB "
            f"per worker and {large['main_peak_rss_mb']:.0f} MiB in the main process (which holds the whole "
            f"table); saved as {large['table_file']}. Other processes kept {large['other_cores_busy']:.2f} "
            "cores busy meanwhile.",
            f"- Projection: {PROJECTED_DESIGNS:.2e} designs (12 variables x 5 levels) x {large['scenarios']} scenarios "
            f"on {PROJECTED_CORES} cores at this per-core rate: {hours:.2f} h ({hours * 60:.0f} min), in sub-grids of "
            "at most 5e6 designs (see docs/cluster.md).",
        ]
    return out


CPU_ROLES = (("main_thread", "run_grid (main thread)"), ("main_event_loop", "dask event loop (main process)"),
             ("main_other", "other main-process threads"), ("workers_compute", "workers: evaluation"),
             ("workers_other", "workers: other threads"))


def _cpu_split_lines(warm: pd.DataFrame) -> list[str]:
    """Median CPU seconds per run by role (:func:`_cpu_split`) for each backend on the first grid."""
    runs = warm[warm["table"] == "npz"]
    groups = [(f"{b} x{n}", g) for (b, n), g in runs.groupby(["backend", "n_jobs"], sort=False)]
    out = ["", "## Where the CPU goes", "",
           "CPU seconds per run of the first grid by role (median of the repeats; a worker's busiest thread is "
           "taken as its evaluation). On two cores every CPU second beside the workers' evaluation is taken "
           "from them.", "",
           "| role | " + " | ".join(name for name, _ in groups) + " |",
           "|---|" + "---:|" * len(groups)]
    med = {name: g[[f"cpu_{k}_s" for k, _ in CPU_ROLES] + ["wall_s"]].median() for name, g in groups}
    for key, label in CPU_ROLES:
        out.append(f"| {label} | " + " | ".join(f"{med[name][f'cpu_{key}_s']:.3f}" for name, _ in groups) + " |")
    out.append("| **all** | " + " | ".join(
        f"{sum(med[name][f'cpu_{k}_s'] for k, _ in CPU_ROLES):.3f}" for name, _ in groups) + " |")
    out.append("| wall (s) | " + " | ".join(f"{med[name]['wall_s']:.3f}" for name, _ in groups) + " |")
    if "dask x2" in med and "loky x2" in med:
        def machinery(name):
            m = med[name]
            return m["cpu_main_event_loop_s"] + m["cpu_main_other_s"] + m["cpu_workers_other_s"]
        d, lk = med["dask x2"], med["loky x2"]
        out += ["", f"- dask's machinery (its event loops in this process and in the workers, and this process's "
                f"other threads) took {machinery('dask x2'):.3f} CPU s per run against loky's "
                f"{machinery('loky x2'):.3f}; the workers' evaluation {d['cpu_workers_compute_s']:.3f} against "
                f"{lk['cpu_workers_compute_s']:.3f}. On a LocalCluster the scheduler, the client and the nannies "
                "run in this process's event loop, on the workers' two cores; on a cluster they have cores of "
                "their own (docs/cluster.md)."]
    return out


def _pair_speedup(runs: pd.DataFrame) -> float:
    """Two-worker over one-worker rate, fastest run of each."""
    best = runs.groupby("n_jobs")["rate"].max()
    return best.loc[2] / best.loc[1]


def _single_pairs(runs: pd.DataFrame) -> str:
    """The spread of the speed-up over single repeats (a one- and a two-worker run side by side)."""
    ratios = (runs.groupby("run").apply(lambda g: g.loc[g["n_jobs"] == 2, "rate"].max()
                                        / g.loc[g["n_jobs"] == 1, "rate"].max(), include_groups=False))
    return f"single repeats {ratios.min():.2f}-{ratios.max():.2f}x"


def _pair_lines(title: str, intro: str, runs: pd.DataFrame) -> list[str]:
    """One- and two-worker runs of one grid: rates, the speed-up against the target, each run."""
    best = runs.groupby("n_jobs")[["rate", "rate_evaluate", "rate_per_cpu_s"]].max()
    speedup = _pair_speedup(runs)
    first = runs.iloc[0]
    out = ["", f"## {title}", "",
           f"{intro} {int(first['designs']):,} designs x {int(first['scenarios'])} scenarios, chunks of "
           f"{int(first['chunk_size'])}; one and two loky workers alternating, {len(runs) // 2} time(s) each, "
           "the fastest run counting.", "",
           "| workers | rate (designs x scenarios / s) | per core | evaluation phase only | per CPU second |",
           "|---:|---:|---:|---:|---:|"]
    for n in (1, 2):
        out.append(f"| {n} | {best.loc[n, 'rate']:.0f} | {best.loc[n, 'rate'] / n:.0f} | "
                   f"{best.loc[n, 'rate_evaluate']:.0f} | {best.loc[n, 'rate_per_cpu_s']:.0f} |")
    ok = "met" if speedup >= TARGET_SPEEDUP else "NOT met"
    evaluation = best.loc[2, "rate_evaluate"] / best.loc[1, "rate_evaluate"]
    out += ["", f"- Speed-up one -> two workers: **{speedup:.2f}x** (evaluation phase {evaluation:.2f}x; "
            f"{_single_pairs(runs)}); target >= {TARGET_SPEEDUP}x: {ok}.",
            "", "| run | workers | wall (s) | set-up (s) | evaluation (s) | assembly (s) | saving (s) | "
            "other cores busy |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for _, r in runs.iterrows():
        out.append(f"| {r['run']} | {r['backend']} x{r['n_jobs']} | {r['wall_s']:.2f} | {r['setup_s']:.2f} | "
                   f"{r['evaluate_s']:.2f} | {r['assemble_s']:.2f} | {r['save_s']:.2f} | "
                   f"{r['other_cores_busy']:.2f} |")
    return out


def default_out(quick: bool) -> Path:
    """The results folder: ``results/<name>``, or under ``results/_scratch/`` for ``--quick``, so
    that a quick run never overwrites the committed results."""
    return ROOT / "results" / ("_scratch" if quick else "") / "benchmarks"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 levels (729 designs), one repeat")
    parser.add_argument("--repeats", type=int, default=5,
                        help="runs per configuration (default 5: the fastest counts, and the cores are shared)")
    parser.add_argument("--dask", action="store_true",
                        help="also a 2-worker dask LocalCluster, and a 10^6-design grid on it")
    parser.add_argument("--large-levels", type=int, default=None,
                        help="levels of the study-sized grid (default 10: 10^6 designs; --quick 4), run on one "
                             "and two loky workers and, with --dask, on the cluster")
    parser.add_argument("--large-repeats", type=int, default=2,
                        help="runs of the study-sized grid per worker count (default 2: about 100 s a pair here)")
    parser.add_argument("--out", type=Path, default=None,
                        help="output folder (default results/benchmarks; --quick: results/_scratch/benchmarks)")
    args = parser.parse_args(argv)
    args.out = args.out or default_out(args.quick)
    levels = 3 if args.quick else 5
    repeats = 1 if args.quick else args.repeats
    # The linear model (rate_laws="linear"): the grid machinery's throughput, comparable with
    # earlier runs. Equivalent damping of the damper laws and friction solves a fixed point per design and scenario,
    # about 9 times the evaluations (truckride.physics.equivalent).
    problem = DesignProblem(variables=default_variables(Vehicle.reference(), VARIABLES),
                            scenarios=list(DEFAULT_SCENARIOS), rate_laws="linear")

    rows, tables, large, heap, task_cost = [], {}, None, None, None
    with tempfile.TemporaryDirectory(prefix="benchmark_grid-") as tmp:
        tmp = Path(tmp)
        # Start-up: the first two-worker run spawns the processes and imports the package there.
        _shutdown_workers()
        row, _ = _run(problem, levels, 2, tmp / "cold", "cold-start")
        rows.append(row)
        if args.dask:
            # Before the large runs: measured after them, with the page cache full of their
            # files, a chunk took 1,600 faults before settling and 1,200 after, against 2,500
            # and 0 on a machine at rest, so the counts there say more about the kernel.
            chunk = grid_designs(problem, levels=levels)[problem.names].to_numpy(dtype=float)[:int(row["chunk_size"])]
            heap = {"designs": len(chunk), **_heap_effect(problem, chunk)}
            task_cost = _dask_task_cost(chunk)
        # dask on one worker: the scheduler then has a core of its own, as on a cluster.
        configs = [(1, False, "npz"), (2, False, "npz")] + ([(2, True, "npz"), (1, True, "npz")] if args.dask
                                                            else []) + [(2, False, "csv")]
        for rep in range(repeats):
            for n_jobs, on_dask, fmt in configs:
                key = f"dask x{n_jobs}" if on_dask else n_jobs if fmt == "npz" else "2 (table.csv)"
                args_run = (problem, levels, n_jobs, tmp / f"{key}-{rep}".replace(" ", "-"), f"repeat {rep + 1}")
                row, table = _on_fresh_cluster(problem, lambda client: _run(*args_run, client, fmt), n_jobs) \
                    if on_dask else _run(*args_run, None, fmt)
                rows.append(row)
                tables.setdefault(key, table)
        ceiling = _compute_ceiling(problem, levels, int(rows[0]["chunk_size"]), repeats)
        # Fixed costs (set-up, assembly, saving: ~0.1 s) weigh on the 1 s grid above; the same
        # six variables at one more level (46,656 designs) show the scaling of a study-size grid.
        # On dask too: how its share of a run's fixed costs falls with the grid's size.
        for rep in range(repeats):
            for n_jobs, on_dask in [(1, False), (2, False)] + ([(2, True)] if args.dask else []):
                args_run = (problem, levels + 1, n_jobs, tmp / f"larger-{n_jobs}{'-dask' * on_dask}-{rep}",
                            f"larger {rep + 1}")
                row, _ = _on_fresh_cluster(problem, lambda client: _run(*args_run, client)) if on_dask \
                    else _run(*args_run)
                rows.append(row)
        # The size of grid a study runs (10^6 designs): fixed costs are about 3 % of it.
        large_levels = args.large_levels or (4 if args.quick else 10)
        for rep in range(1 if args.quick else args.large_repeats):
            for n_jobs in (1, 2):
                # A fresh folder each time, as above: clearing an earlier run's 2 GB of chunks and
                # replacing its table would add seconds of file-system work to the run.
                out = tmp / f"study-size-{n_jobs}-{rep}"
                row, table = _run(problem, large_levels, n_jobs, out, f"study size {rep + 1}")
                del table  # 2 GB: one at a time
                shutil.rmtree(out)
                rows.append(row)
        if args.dask:
            large = _on_fresh_cluster(problem, lambda client: _large_run(problem, client, tmp / "large", large_levels))
    identical = all(tables[1].equals(t) for t in tables.values())

    df = pd.DataFrame(rows)
    larger_all = df[df["run"].str.startswith("larger")]
    larger, larger_dask = larger_all[larger_all["backend"] != "dask"], larger_all[larger_all["backend"] == "dask"]
    study_size = df[df["run"].str.startswith("study size")]
    df = df[~df["run"].str.startswith(("larger", "study size"))]
    warm = df[df["run"] != "cold-start"]
    loky = warm[(warm["backend"] != "dask") & (warm["table"] == "npz")]
    csv_rate = warm[warm["table"] == "csv"]["rate"].max()
    best = loky.groupby("n_jobs")["rate"].max()
    best_eval = loky.groupby("n_jobs")["rate_evaluate"].max()
    best_cpu = loky.groupby("n_jobs")["rate_per_cpu_s"].max()
    efficiency = best_cpu[2] / best_cpu[1]
    speedup = best[2] / best[1]
    per_core = {n: best[n] / n for n in (1, 2)}
    cold = df[df["run"] == "cold-start"].iloc[0]
    startup = cold["wall_s"] - loky[loky["n_jobs"] == 2]["wall_s"].min()
    ceil_ratio = ceiling["one_process_s"].min() / ceiling["two_processes_s"].min()
    # Each of the two loops does the one loop's work: the speed-up is twice the time ratio.
    loop_ratio = 2 * ceiling["loop_one_s"].min() / ceiling["loop_two_s"].min()
    fastest2 = loky[loky["n_jobs"] == 2].sort_values("wall_s").iloc[0]
    fixed = fastest2["wall_s"] - fastest2["evaluate_s"]
    # Fixed costs F allowed by the target when evaluation scales at the ceiling c and takes E1 on
    # one worker: (F + E1) / (F + E1 / c) >= target  <=>  F <= E1 (1 - target / c) / (target - 1).
    e1 = loky[loky["n_jobs"] == 1]["evaluate_s"].min()
    allowed = e1 * (1 - TARGET_SPEEDUP / ceil_ratio) / (TARGET_SPEEDUP - 1)
    room = (f"at most {allowed:.3f} s" if allowed > 0 else "no room at all: the ceiling is below the target")

    args.out.mkdir(parents=True, exist_ok=True)
    pd.concat([df, larger_all, study_size]).to_csv(args.out / "grid.csv", index=False, float_format="%.6g")
    by_size = [(int(cold["designs"]), speedup), (int(larger.iloc[0]["designs"]), _pair_speedup(larger)),
               (int(study_size.iloc[0]["designs"]), _pair_speedup(study_size))]
    ok = lambda flag: "met" if flag else "NOT met"  # noqa: E731
    cmd = "python studies/benchmark_grid.py" + (" " + " ".join(sys.argv[1:]) if argv is None and sys.argv[1:] else "")
    rev = git_revision(ROOT)
    lines = [
        "# Grid throughput: one versus two local workers", "",
        f"Command: `{cmd}` ({_dt.datetime.now(_dt.timezone.utc).isoformat(timespec='seconds')}, "
        f"commit {rev['commit'] and rev['commit'][:10]}{' + local changes' if rev['dirty'] else ''}).",
        f"Machine: {platform.platform()}, {os.cpu_count()} logical cores, Python {platform.python_version()}; "
        "BLAS limited to one thread per process.", "",
        f"Grid: full factorial of {len(VARIABLES)} variables x {levels} levels = {int(cold['designs'])} designs "
        f"x {int(cold['scenarios'])} scenarios, chunks of {int(cold['chunk_size'])} designs. "
        "Rate = designs x scenarios / wall time of the whole `run_grid` call (evaluation, checkpoint files, "
        "assembly, saving the table as table.npz); the evaluation-phase rate leaves out assembly and saving; "
        "per CPU second divides by the CPU time of all the run's processes instead (what one core does "
        "when it is not waiting for the shared machine). "
        f"Each configuration ran {repeats} time(s), alternating; the fastest run counts.", "",
        "Two-worker speed-up by grid size (target >= 1.8x): "
        + "; ".join(f"{n:,} designs {x:.2f}x ({ok(x >= TARGET_SPEEDUP)})" for n, x in by_size)
        + ". The machine's two cores are shared and its speed drifts from run to run, so single "
        "repeats spread widely (below); each run starts after `os.sync()`, so that no earlier run's "
        "files are written back during it." + f" A run's fixed costs (set-up, assembly, saving: {fixed:.3f} s in the fastest two-worker run "
        "of the first grid) weigh on a grid of a second or two and vanish on the study-sized one, where "
        "the evaluation's own scaling on this machine's two cores sets the speed-up (sections below).", "",
        "| workers | rate (designs x scenarios / s) | per core | evaluation phase only | per CPU second |",
        "|---:|---:|---:|---:|---:|",
    ]
    for n in (1, 2):
        lines.append(f"| {n} | {best[n]:.0f} | {per_core[n]:.0f} | {best_eval[n]:.0f} | {best_cpu[n]:.0f} |")
    lines += [
        "",
        f"- Speed-up one -> two workers: **{speedup:.2f}x** (evaluation phase: "
        f"{best_eval[2] / best_eval[1]:.2f}x; {_single_pairs(loky)}); target >= {TARGET_SPEEDUP}x: "
        f"{ok(speedup >= TARGET_SPEEDUP)}.",
        f"- What two cores give for this work (the evaluation alone, `DesignProblem.evaluate_batch` on the "
        f"same chunks in one worker, then split between two workers started at the same instant; no "
        f"files, assembly or saving): fastest {ceiling['one_process_s'].min():.3f} s against "
        f"{ceiling['two_processes_s'].min():.3f} s, **{ceil_ratio:.2f}x** (single repeats "
        f"{(ceiling['one_process_s'] / ceiling['two_processes_s']).min():.2f}-"
        f"{(ceiling['one_process_s'] / ceiling['two_processes_s']).max():.2f}x: this machine's cores are "
        f"shared). A loop of integer arithmetic that needs nothing from caches or memory, run the same way, "
        f"gets {loop_ratio:.2f}x (single repeats {(2 * ceiling['loop_one_s'] / ceiling['loop_two_s']).min():.2f}-"
        f"{(2 * ceiling['loop_one_s'] / ceiling['loop_two_s']).max():.2f}x), what the machine gives two processes "
        f"at once; {_against_loop(ceil_ratio, loop_ratio)} The grid's speed-up is {speedup / ceil_ratio:.2f} "
        "of the evaluation's; at this ceiling the "
        f"{TARGET_SPEEDUP}x target leaves the run's fixed costs (set-up, assembly, saving: "
        f"{fixed:.3f} s in the fastest two-worker run) {room}.",
        f"- Per-core rate: {per_core[1]:.0f} (one worker), {per_core[2]:.0f} (two); target >= "
        f"{TARGET_PER_CORE:.0f}: {ok(min(per_core.values()) >= TARGET_PER_CORE)} in wall time; per CPU second "
        f"{best_cpu[1]:.0f} (one worker), {best_cpu[2]:.0f} (two): {ok(best_cpu.min() >= TARGET_PER_CORE)}.",
        f"- The same grid saved as table.csv (two workers format their chunks' rows as text, at about "
        f"3 us per float): {csv_rate:.0f} designs x scenarios / s, {csv_rate / best[2]:.2f} of the table.npz rate. "
        "Studies write table.csv up to `grid.CSV_MAX_DESIGNS` designs (`run_grid(table_format=...)`).",
        f"- Work per CPU second (all processes of the run: main and workers) with two workers is "
        f"{efficiency:.2f} of that with one, so on two otherwise idle cores the speed-up could reach "
        f"at most {2 * efficiency:.2f}x (an upper bound from CPU time, not a measurement).",
        f"- Worker start-up (first two-worker run minus the fastest warm one): {startup:.1f} s; "
        "loky keeps the workers for later runs.",
        f"- Tables of {', '.join(map(str, tables))} identical bit for bit: {'yes' if identical else 'NO'} "
        "(1: this process; 2: two loky workers" + ("; dask x2, dask x1: LocalClusters of two and one workers)."
                                                  if "dask x2" in tables else ")."),
        f"- Machine load: other processes kept {warm['other_cores_busy'].min():.2f} to "
        f"{warm['other_cores_busy'].max():.2f} of the {os.cpu_count()} cores busy during the runs "
        "(from /proc/stat less this run's own CPU time); 1-minute load average "
        f"{warm['load1_before'].min():.2f} to {warm[['load1_before', 'load1_after']].max().max():.2f} "
        "(it counts this benchmark's own processes too). Every run is in grid.csv.",
        "",
        "| run | workers | table | wall (s) | rate | per CPU second | other cores busy | load before | load after |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|",
    ]
    for _, r in df.iterrows():
        lines.append(f"| {r['run']} | {r['backend']} x{r['n_jobs']} | {r['table']} | {r['wall_s']:.2f} | {r['rate']:.0f} | "
                     f"{r['rate_per_cpu_s']:.0f} | {r['other_cores_busy']:.2f} | "
                     f"{r['load1_before']:.2f} | {r['load1_after']:.2f} |")
    lines += _pair_lines("A larger grid", "The same six variables at one more level:", larger)
    lines += _pair_lines("A study-sized grid", f"The same six variables at {large_levels} levels, the size of "
                         "grid a study runs (docs/cluster.md):", study_size)
    if args.dask:
        lines += _dask_lines(warm, best, large, study_size, heap, larger, larger_dask, task_cost)
    lines += _cpu_split_lines(warm)
    (args.out / "grid.md").write_text("\n".join(lines) + "\n")
    write_json(args.out / "grid.provenance.json", provenance({"benchmark": "grid", "argv": argv}))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
