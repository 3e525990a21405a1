"""Adversarial robustness cases (issue 14): exit code, wall time and peak RSS per case.

Runs every case as a fresh ``python -m homdisc_cli.cli ...`` process of the tree given by
``--tree`` (default: this checkout), with a timeout, one case at a time, and prints a
Markdown table (``--json FILE`` also writes the raw numbers)::

    python benchmarks/robustness_cases.py --tree /work/wt/baseline --json before.json
    python benchmarks/robustness_cases.py --json after.json
    python benchmarks/robustness_cases.py --only alias_bomb,fifo   # a subset

Peak RSS is the larger of the main process's ``ru_maxrss`` (``wait4``) and the polled sum
of the resident sets of its whole process group (batch workers). Each case runs under an
address-space limit (``--mem-cap``, default 6 GiB) so that a runaway allocation of the code
under test cannot take the shared machine down: a case that hits it shows "MemoryError"/
"killed" in its note. ``note`` says what went wrong (traceback, deleted user file, stale
files, ...), checked after the run.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent.parent

CHAIN3 = {
    "A": [[0, 1, 0], [0, 0, 1], [0, 0, 0]],
    "B": [[0], [0], [1]],
    "mu": -0.25,
    "rho": 1.0,
    "h": 0.05,
    "design": {
        "X": [[1.0, -1.5, 0.6063], [-1.5, 3.5187, -4.3984], [0.6063, -4.3984, 49.3488]],
        "Y": [[2.8828, -39.4523, -49.3488]],
    },
    "simulation": {"x0": [1, -1, 0], "t_final": 2.0, "schemes": ["explicit", "consistent"]},
    "certify": {"delta_points": 20, "sphere_points": 50, "k_max": 3},
}


def spec(**over: Any) -> dict[str, Any]:
    d = json.loads(json.dumps(CHAIN3))
    for k, v in over.items():
        if "." in k:
            a, b = k.split(".", 1)
            d.setdefault(a, {})[b] = v
        elif v is None:
            d.pop(k, None)
        else:
            d[k] = v
    return d


def chain(n: int, scale: float = 1.0) -> dict[str, Any]:
    A = [[scale if j == i + 1 else 0 for j in range(n)] for i in range(n)]
    B = [[0]] * (n - 1) + [[1]]
    return spec(A=A, B=B, design=None, **{"simulation.x0": [1] + [0] * (n - 1)})


def write(path: Path, obj: Any) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(obj, (str, bytes)):
        (path.write_bytes if isinstance(obj, bytes) else path.write_text)(obj)
    else:
        path.write_text(json.dumps(obj))  # JSON is YAML
    return path


def snapshot(d: Path) -> dict[str, bytes]:
    if not d.is_dir():
        return {}
    return {p.relative_to(d).as_posix(): p.read_bytes() for p in sorted(d.rglob("*"))
            if p.is_file()}


class Case:
    """One adversarial run: ``setup(tmp)`` returns the CLI args (after ``homdisc``);
    ``pre`` runs untimed before; ``check(tmp, proc)`` returns a note ('' = fine)."""

    def __init__(self, name: str, setup: Callable[[Path], list[str]], *,
                 pre: Callable[[Path, Callable[[list[str]], Any]], None] | None = None,
                 check: Callable[[Path, dict[str, Any]], str] | None = None,
                 signal_after: tuple[int, float] | None = None,
                 shell: bool = False, fsize: int | None = None, stdout: str | None = None,
                 server: Callable[[], Any] | None = None):
        self.name, self.setup, self.pre, self.check = name, setup, pre, check
        self.signal_after, self.shell, self.fsize, self.stdout = signal_after, shell, fsize, stdout
        self.server = server


# ---------------------------------------------------------------------------- servers


def _serve(handler: Callable[[socket.socket], None]) -> tuple[int, Callable[[], None]]:
    srv = socket.socket()
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    srv.bind(("127.0.0.1", 0))
    srv.listen(16)
    stop = threading.Event()
    conns: list[socket.socket] = []

    def loop() -> None:
        srv.settimeout(0.2)
        while not stop.is_set():
            try:
                c, _ = srv.accept()
            except OSError:
                continue
            conns.append(c)
            threading.Thread(target=handler, args=(c,), daemon=True).start()

    threading.Thread(target=loop, daemon=True).start()

    def close() -> None:
        stop.set()
        for c in conns:
            with contextlib.suppress(OSError):
                c.close()
        srv.close()

    return srv.getsockname()[1], close


def _http(c: socket.socket) -> None:
    with contextlib.suppress(OSError):
        c.recv(65536)
        c.sendall(b"HTTP/1.1 200 OK\r\nContent-Length: 5\r\n\r\nhello")


def _silent(c: socket.socket) -> None:
    time.sleep(600)


# ---------------------------------------------------------------------------- cases


def _cases() -> list[Case]:  # noqa: C901 - a flat list of cases
    cs: list[Case] = []

    def add(*a: Any, **k: Any) -> None:
        cs.append(Case(*a, **k))

    # -- data loss / corruption ------------------------------------------------
    def batch_user_file_pre(t: Path, run: Callable[[list[str]], Any]) -> None:
        write(t / "specs/s.yaml", spec(**{"simulation.schemes": ["explicit"]}))
        run(["batch", str(t / "specs"), "-o", str(t / "OUT"), "-j", "1", "--stages", "design"])
        write(t / "OUT/s/notes.txt", "my notes")
        write(t / "OUT/s/sub/keep.txt", "keep")

    add("batch_deletes_user_files_in_case_dir",
        lambda t: ["batch", str(t / "specs"), "-o", str(t / "OUT"), "-j", "1",
                   "--stages", "design"],
        pre=batch_user_file_pre,
        check=lambda t, r: "" if (t / "OUT/s/notes.txt").exists()
        and (t / "OUT/s/sub/keep.txt").exists() else "user files in OUT/s/ deleted")

    def full_pre(t: Path, run: Callable[[list[str]], Any]) -> None:
        write(t / "a.yaml", spec(name="plant-a", **{"simulation.schemes": ["explicit"]}))
        run(["simulate", str(t / "a.yaml"), "-o", str(t / "OUT")])
        (t / "before.json").write_text(json.dumps(
            {k: v.hex() for k, v in snapshot(t / "OUT").items()}))
        write(t / "b.yaml", spec(name="plant-b", **{"simulation.intersample": 200,
                                                    "simulation.t_final": 4.0}))

    def full_check(t: Path, r: dict[str, Any]) -> str:
        before = json.loads((t / "before.json").read_text())
        after = {k: v.hex() for k, v in snapshot(t / "OUT").items()}
        if r["exit"] == 0:
            return "write did not fail?"
        return "" if after == before else (
            f"OUT mixed: {len(set(after) - set(before))} new, "
            f"{sum(before.get(k) != v for k, v in after.items() if k in before)} changed files")

    add("disk_full_mixes_runs",
        lambda t: ["simulate", str(t / "b.yaml"), "-o", str(t / "OUT")],
        pre=full_pre, fsize=200_000, check=full_check)

    def stale_pre(t: Path, run: Callable[[list[str]], Any]) -> None:
        write(t / "s.yaml", spec())
        run(["simulate", str(t / "s.yaml"), "-o", str(t / "OUT"), "-s", "explicit",
             "-s", "consistent"])
        write(t / "OUT/user.txt", "mine")

    add("rerun_keeps_stale_files",
        lambda t: ["simulate", str(t / "s.yaml"), "-o", str(t / "OUT"), "-s", "explicit"],
        pre=stale_pre,
        check=lambda t, r: ("stale trajectory_consistent.csv kept"
                            if (t / "OUT/trajectory_consistent.csv").exists() else "")
        + ("" if (t / "OUT/user.txt").exists() else " user.txt deleted"))

    def conc_setup(t: Path) -> list[str]:
        write(t / "a.yaml", spec(name="plant-a", **{"simulation.t_final": 6.0}))
        write(t / "b.yaml", spec(name="plant-b", mu=-0.5, design=None,
                                 **{"simulation.t_final": 6.0}))
        return ["simulate {a} -o {o} -s explicit -s consistent > {t}/1.log 2>&1 & p=$!; "
                "simulate {b} -o {o} -s explicit -s full > {t}/2.log 2>&1; e2=$?; wait $p; "
                "echo $? $e2 > {t}/codes".format(a=t / "a.yaml", b=t / "b.yaml",
                                                 o=t / "OUT", t=t)]

    def conc_check(t: Path, r: dict[str, Any]) -> str:
        codes = (t / "codes").read_text().split() if (t / "codes").exists() else ["?", "?"]
        names = sorted(snapshot(t / "OUT"))
        mixed = "trajectory_consistent.csv" in names and "trajectory_full.csv" in names
        return f"exit codes {'/'.join(codes)}" + ("; files of both runs mixed" if mixed else "")

    add("concurrent_runs_interleave", conc_setup, shell=True, check=conc_check)

    def bint_pre(t: Path, run: Callable[[list[str]], Any]) -> None:
        for i in range(3):
            write(t / f"specs/s{i}.yaml", spec(mu=-0.25 - 0.1 * i, design=None))
        run(["batch", str(t / "specs"), "-o", str(t / "OUT"), "-j", "1",
             "--stages", "design", "--no-progress"])
        (t / "mark").write_text("")
        time.sleep(0.05)

    def bint_check(t: Path, r: dict[str, Any]) -> str:
        j = t / "OUT/junit.xml"
        if j.exists() and j.stat().st_mtime < (t / "mark").stat().st_mtime:
            return "stale junit.xml/summary of the previous run left"
        return "" if j.exists() else "no junit.xml written"

    add("batch_interrupt_stale_reports",
        lambda t: ["batch", str(t / "specs"), "-o", str(t / "OUT"), "-j", "1", "--no-progress",
                   "--stages", "design,certify,simulate"],
        pre=bint_pre, signal_after=(signal.SIGINT, 4.0), check=bint_check)

    def reserved_setup(t: Path) -> list[str]:
        write(t / "specs/a.yaml", spec(name="junit.xml"))
        write(t / "specs/b.yaml", spec(name="summary.json"))
        return ["batch", str(t / "specs"), "-o", str(t / "OUT"), "-j", "1", "--stages", "design"]

    add("batch_reserved_report_names", reserved_setup,
        check=lambda t, r: "" if (t / "OUT/junit.xml").is_file()
        and (t / "OUT/summary.json").is_file() else "reports clobbered/missing")

    def big_xy(t: Path) -> list[str]:
        s = spec()
        s["design"] = {k: [[1e300 * e for e in row] for row in v] for k, v in s["design"].items()}
        write(t / "s.yaml", s)
        return ["design", str(t / "s.yaml"), "-o", str(t / "OUT")]

    add("given_XY_1e300_passes", big_xy,
        check=lambda t, r: "accepted (exit 0)" if r["exit"] == 0 else "")

    def own_pre(t: Path, run: Callable[[list[str]], Any]) -> None:
        write(t / "tree/a.yaml", spec())
        run(["batch", str(t / "tree/**/*.yaml"), "-o", str(t / "tree/out"), "-j", "1",
             "--stages", "design"])

    def own_check(t: Path, r: dict[str, Any]) -> str:
        try:
            n = json.loads((t / "tree/out/summary.json").read_text())["totals"]["cases"]
        except (OSError, ValueError, KeyError):
            return "no summary"
        return f"{n} cases (reads its own outputs)" if n != 1 else ""

    add("batch_reads_own_output",
        lambda t: ["batch", str(t / "tree/**/*.yaml"), "-o", str(t / "tree/out"), "-j", "1",
                   "--stages", "design"],
        pre=own_pre, check=own_check)

    # -- crashes ---------------------------------------------------------------
    def one(name: str, cmd: str, s: dict[str, Any] | str, *extra: str, **kw: Any) -> None:
        def setup(t: Path) -> list[str]:
            write(t / "s.yaml", s)
            return [cmd, str(t / "s.yaml"), "-o", str(t / "OUT"), *extra]
        add(name, setup, **kw)

    one("certify_small_mu", "certify", spec(mu=-0.005, design=None))
    one("certify_delta_min_fraction_1e-300", "certify",
        spec(**{"certify.delta_min_fraction": 1e-300}))
    one("simulate_mu_denormal", "simulate", spec(mu=-5e-324, design=None))
    one("block_mu_1e-12_coupling_1e300", "simulate",
        spec(A=[[0, 1e300], [0, 0]], B=[[1, 0], [0, 1]], blocks=[1, 1], mu=[1e-12, 1e-12],
             rho=[1.0, 1.0], design=None, **{"simulation.x0": [1, 1]}))
    deep = "name: x\nA: " + "[" * 500 + "]" * 500 + "\n"
    one("yaml_nested_500_design", "design", deep)

    def deep_batch(t: Path) -> list[str]:
        write(t / "specs/deep.yaml", deep)
        write(t / "specs/ok.yaml", spec())
        return ["batch", str(t / "specs"), "-o", str(t / "OUT"), "-j", "1", "--stages", "design"]

    add("yaml_nested_500_batch", deep_batch,
        check=lambda t, r: "" if (t / "OUT/summary.json").exists() else "batch aborted")
    one("simulate_t_final_1e9", "simulate", spec(), "--t-final", "1e9")
    one("simulate_t_final_1e6", "simulate", spec(**{"simulation.t_final": 1e6}))
    one("simulate_intersample_1e9", "simulate", spec(), "--intersample", "1000000000")
    one("simulate_intersample_1e6", "simulate", spec(**{"simulation.intersample": 1000000}))
    one("certify_delta_points_1e9", "certify", spec(), "--delta-points", "1000000000")
    one("certify_sphere_points_1e9", "certify", spec(), "--sphere-points", "1000000000")
    one("certify_k_max_1e9", "certify", spec(), "--k-max", "1000000000")
    one("certify_grid_1e5x1e5", "certify", spec(), "--delta-points", "100000",
        "--sphere-points", "100000")
    one("design_chain_100", "design", chain(100))
    one("design_chain_300", "design", chain(300))
    one("design_chain_1000", "design", chain(1000))

    def sweep_setup(t: Path) -> list[str]:
        s = spec()
        s["h"] = {"sweep": {"start": 0.01, "stop": 0.1, "num": 100_000_000}}
        write(t / "specs/s.yaml", s)
        return ["batch", str(t / "specs"), "-o", str(t / "OUT"), "-j", "1", "--stages", "design"]

    add("batch_sweep_num_1e8", sweep_setup)
    add("design_dev_zero", lambda t: ["design", "/dev/zero", "-o", str(t / "OUT")])

    def fifo(t: Path) -> list[str]:
        os.mkfifo(t / "f.yaml")
        return ["design", str(t / "f.yaml"), "-o", str(t / "OUT")]

    add("design_fifo", fifo)
    x0big = spec(**{"simulation.x0": [1.7e308, 0, 0], "simulation.schemes": ["explicit",
                                                                              "consistent"]})
    one("simulate_x0_1.7e308", "simulate", x0big)
    one("simulate_x0_1e300_mu_pos", "simulate",
        spec(mu=0.25, h=0.2, design=None, **{"simulation.x0": [1e300, -1e300, 0]}))
    one("simulate_x0_list_20MB", "simulate",
        "A: [[0, 1], [0, 0]]\nB: [[0], [1]]\nmu: -0.5\nrho: 1\nh: 0.05\n"
        "simulation: {t_final: 1, x0: [" + ", ".join(["1.2345678"] * 2_000_000) + "]}\n")

    def sched(handler: Callable[[socket.socket], None], name: str) -> None:
        holder: dict[str, Any] = {}

        def setup(t: Path) -> list[str]:
            port, close = _serve(handler)
            holder["close"] = close
            write(t / "specs/s.yaml", spec())
            return ["batch", str(t / "specs"), "-o", str(t / "OUT"), "--stages", "design",
                    "--scheduler", f"tcp://127.0.0.1:{port}"]

        def check(t: Path, r: dict[str, Any]) -> str:
            holder.pop("close", lambda: None)()
            return ""

        add(name, setup, check=check)

    sched(_http, "batch_scheduler_port_http")
    sched(_silent, "batch_scheduler_port_silent")

    # -- hangs -----------------------------------------------------------------
    def bomb(levels: int) -> str:
        lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x]"]
        for i in range(1, levels):
            p = f"*a{i - 1}"
            lines.append(f"a{i}: &a{i} [{', '.join([p] * 9)}]")
        lines.append(f"name: *a{levels - 1}")
        return "\n".join(lines) + "\n"

    one("alias_bomb_8_levels", "design", bomb(8))
    one("alias_bomb_10_levels", "design", bomb(10))

    def bomb_batch(t: Path) -> list[str]:
        write(t / "specs/b.yaml", bomb(6) + "".join(
            f"{k}: {json.dumps(v)}\n" for k, v in spec().items() if k != "name"))
        return ["batch", str(t / "specs"), "-o", str(t / "OUT"), "-j", "1", "--stages", "design"]

    def bomb_batch_check(t: Path, r: dict[str, Any]) -> str:
        sizes = [p.stat().st_size for p in (t / "OUT").rglob("spec.yaml")]
        return f"spec.yaml copy {max(sizes) / 1e6:.1f} MB" if sizes and max(sizes) > 1e6 else ""

    add("alias_bomb_batch", bomb_batch, check=bomb_batch_check)
    one("simulate_two_blocks_continuous", "simulate",
        spec(A=[[0, 1], [0, 0]], B=[[1, 0], [0, 1]], blocks=[1, 1], mu=[-1, -1], rho=[1, 1],
             design=None, **{"simulation.x0": [1, 1], "simulation.t_final": 4.0}),
        "-s", "continuous")

    def slow_specs(t: Path, k: int) -> None:
        for i in range(k):
            write(t / f"specs/s{i}.yaml", spec(mu=-0.25 - 0.05 * i, design=None,
                                               **{"simulation.t_final": 2000.0,
                                                  "certify.delta_points": 200,
                                                  "certify.sphere_points": 2000,
                                                  "certify.k_max": 10}))

    def timeout_setup(t: Path) -> list[str]:
        slow_specs(t, 1)
        write(t / "specs/fast.yaml", spec())
        return ["batch", str(t / "specs"), "-o", str(t / "OUT"), "-j", "1", "--timeout", "5",
                "--no-progress"]

    add("batch_timeout_per_case", timeout_setup)

    def sigint_setup(t: Path) -> list[str]:
        slow_specs(t, 4)
        return ["batch", str(t / "specs"), "-o", str(t / "OUT"), "-j", "2", "--no-progress"]

    add("batch_sigint_stops_workers", sigint_setup, signal_after=(signal.SIGINT, 6.0))
    add("batch_sigterm_stops_workers", sigint_setup, signal_after=(signal.SIGTERM, 6.0))
    add("batch_sigkill_orphans_workers", sigint_setup, signal_after=(signal.SIGKILL, 6.0))

    def jobs_setup(t: Path) -> list[str]:
        for i in range(12):
            write(t / f"specs/s{i}.yaml", spec())
        return ["batch", str(t / "specs"), "-o", str(t / "OUT"), "-j", "1000", "--no-progress",
                "--stages", "design"]

    add("batch_jobs_1000", jobs_setup)

    # -- messages --------------------------------------------------------------
    one("design_chain_scaled_1e-8", "design", chain(3, 1e-8))
    one("design_rho_1e12", "design", spec(rho=1e12, design=None))
    one("design_overflow_not_controllable", "design",
        spec(A=[[0, 1e200, 0], [0, 0, 1e200], [0, 0, 0]], design=None))
    one("design_stdout_dev_full", "design", spec(), stdout="/dev/full")
    one("validation_several_errors", "design",
        spec(h=-1, rho=-2, typo_key=1),
        check=None)
    one("yaml11_sexagesimal", "design", "\n".join(
        f"{k}: {json.dumps(v)}" for k, v in spec().items() if k != "h") + "\nh: 1:30\n",
        check=lambda t, r: "read as a number (exit 0)" if r["exit"] == 0 else "")
    one("yaml11_hex_underscore", "design", "\n".join(
        f"{k}: {json.dumps(v)}" for k, v in spec().items() if k not in ("h", "certify"))
        + "\nh: 0x1\ncertify: {delta_points: 1_000}\n",
        check=lambda t, r: "read as a number (exit 0)" if r["exit"] == 0 else "")
    return cs


# ---------------------------------------------------------------------------- runner


def _group_rss(pgid: int) -> tuple[int, int]:
    """(sum of RSS in KiB, number of processes) of process group ``pgid``."""
    tot = n = 0
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                st = f.read().rsplit(")", 1)[1].split()
            if int(st[2]) != pgid or st[0] in "ZX":  # zombies are dead
                continue
            n += 1
            tot += int(st[21]) * (os.sysconf("SC_PAGE_SIZE") // 1024)
        except (OSError, IndexError, ValueError):
            continue
    return tot, n


def run_case(case: Case, tree: Path, timeout: float, mem_cap: int) -> dict[str, Any]:
    tmp = Path(tempfile.mkdtemp(prefix=f"hdrob-{case.name[:20]}-"))
    env = dict(os.environ, PYTHONPATH=str(tree), MPLBACKEND="Agg", OPENBLAS_NUM_THREADS="1",
               OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    py = [sys.executable, "-m", "homdisc_cli.cli"]

    def untimed(args: list[str]) -> Any:
        return subprocess.run(py + args, env=env, capture_output=True, timeout=120, check=False)

    try:
        if case.pre:
            case.pre(tmp, untimed)
        args = case.setup(tmp)
        if case.shell:
            shim = tmp / "homdisc-shim"
            shim.write_text(f"#!/bin/sh\nexec {' '.join(py)} \"$@\"\n")
            shim.chmod(0o755)
            argv = ["bash", "-c", args[0].replace("simulate ", f"{shim} simulate ")]
        else:
            argv = py + args

        def limits() -> None:
            resource.setrlimit(resource.RLIMIT_AS, (mem_cap, mem_cap))
            if case.fsize:
                resource.setrlimit(resource.RLIMIT_FSIZE, (case.fsize, case.fsize))

        out = open(case.stdout, "w") if case.stdout else subprocess.DEVNULL  # noqa: SIM115
        errf = open(tmp / "stderr.txt", "w")  # noqa: SIM115
        t0 = time.perf_counter()
        p = subprocess.Popen(argv, env=env, stdout=out, stderr=errf, cwd=tmp,
                             start_new_session=True, preexec_fn=limits)
        pgid = p.pid
        peak_group, max_procs, status, ru, note = 0, 0, None, None, []
        sent = False
        while True:
            pid, st, r = os.wait4(p.pid, os.WNOHANG)
            if pid:
                status, ru = st, r
                break
            g, k = _group_rss(pgid)
            peak_group, max_procs = max(peak_group, g), max(max_procs, k)
            el = time.perf_counter() - t0
            if case.signal_after and not sent and el >= case.signal_after[1]:
                os.kill(p.pid, case.signal_after[0])
                sent, t_sig = True, el
            if el > timeout:
                note.append(f"TIMEOUT > {timeout:.0f} s (killed)")
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(pgid, signal.SIGKILL)
                _, status, ru = os.wait4(p.pid, 0)
                break
            time.sleep(0.1)
        wall = time.perf_counter() - t0
        p.returncode = 0  # reaped by wait4
        errf.close()
        if case.stdout:
            out.close()
        if sent:
            note.append(f"signal {case.signal_after[0]} at {t_sig:.1f} s, exited "
                        f"{wall - t_sig:.1f} s later")
        # survivors of the process group (workers left behind)
        time.sleep(0.5)
        _, left = _group_rss(pgid)
        if left:
            note.append(f"{left} orphaned process(es) left running")
            with contextlib.suppress(ProcessLookupError):
                os.killpg(pgid, signal.SIGKILL)
        code = os.waitstatus_to_exitcode(status)
        err = (tmp / "stderr.txt").read_text(errors="replace")
        if "Traceback" in err:
            last = [ln for ln in err.strip().splitlines() if ln.strip()][-1]
            note.append(f"traceback: {last[:100]}")
        elif "MemoryError" in err:
            note.append("MemoryError")
        if "Warning" in err:
            note.append("warning on stderr")
        first = err.strip().splitlines()[0][:160] if err.strip() else ""
        if max_procs > 3:
            note.append(f"{max_procs} processes")
        res = {"case": case.name, "exit": code, "time_s": round(wall, 2),
               "peak_rss_mib": round(max(ru.ru_maxrss, peak_group) / 1024, 1),
               "stderr": first}
        if case.check:
            c = case.check(tmp, res)
            if c:
                note.append(c)
        res["note"] = "; ".join(note)
        return res
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tree", type=Path, default=HERE)
    ap.add_argument("--timeout", type=float, default=30.0)
    ap.add_argument("--mem-cap", type=float, default=6.0, help="GiB of address space")
    ap.add_argument("--only", default="")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    cases = _cases()
    if a.only:
        want = set(a.only.split(","))
        cases = [c for c in cases if c.name in want]
    rows = []
    print("| case | exit | time (s) | peak RSS (MiB) | note |")
    print("|---|---|---|---|---|")
    for c in cases:
        r = run_case(c, a.tree.resolve(), a.timeout, int(a.mem_cap * 2**30))
        rows.append(r)
        print(f"| {r['case']} | {r['exit']} | {r['time_s']} | {r['peak_rss_mib']} | "
              f"{r['note'] or r['stderr'][:90]} |", flush=True)
        if a.json:
            a.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
