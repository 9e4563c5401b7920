"""``ez3d bench solver``: the live show's throughput and latency, measured from the outside.

For each capture rate asked for (``--fps 30,60``): start ``ez3d capture`` (the built-in stereo
source at 640×480 unless told otherwise), ``ez3d solver`` and ``ez3d web`` as real processes on
private ports, let them warm up, then for ``--seconds`` subscribe to the solver's ``blendshapes``:

- **pairs/s**: stereo pairs solved and published per second;
- **capture→publish latency**: ``t_pub − t_capture`` of every message (both stamped with the same
  host's ``time.monotonic()``): from the moment the pair was taken to the moment its weights went
  out, decoding, tracking, solving and queueing included;
- **per-stage timings** (p50/p99 ms) from the solver's ``/api/status``: decode, track (both views
  in parallel; each view's own time too), map68, triangulate, pose, solve, filter, publish;
- drops: frames the solver never saw (superseded: a newer pair was waiting) or found stale;
- **CPU per pair** of every process of the show (user + system time from ``/proc/PID/stat``, all
  threads, over the measuring window, divided by the pairs published) and of all together;
- with ``--audience``: a headless Chromium on the audience page ``/`` during the window, the
  frames per second the page received and the browser's CPU per pair (``cpu_ms_per_pair.audience``,
  not in ``all``, which is the show's own);
- ``--reference`` (on unless ``--no-reference``): the stock FaceLandmarker alone on one camera
  (VIDEO mode, blendshapes on) on the same machine in the same run, frames/s and CPU per frame
  (the process' CPU: MediaPipe works on threads of its own), and each phase's pairs/s divided by
  it (``pairs_over_stock_one_camera``: 1 means the whole stereo show runs as fast as the stock
  tracker on one webcam; a capture rate below the peer's frames/s caps it).

The figures depend on the machine and what else runs on it: report them with the command, the
machine and the date (BENCHMARKS.md).
"""
from __future__ import annotations

import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ez3d.bench.harness import free_port, http_json
from ez3d.shared.procs import stop_group


def add_arguments(p) -> None:
    p.add_argument("--fps", default="30,60", help="capture rates to try, comma-separated (default 30,60)")
    p.add_argument("--seconds", type=float, default=15.0, help="measuring time per rate (default 15)")
    p.add_argument("--warmup", type=float, default=4.0, help="seconds to let each run settle first")
    p.add_argument("--source", default=None, help="capture source (default: the built-in performer/photo)")
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--no-web", action="store_true", help="leave the web server out")
    p.add_argument("--tracker", choices=("fast", "mediapipe"), default=None,
                   help="the solver's tracker (default: the solver's default)")
    p.add_argument("--audience", action="store_true",
                   help="a headless Chromium on the audience page during the window (needs playwright)")
    p.add_argument("--no-reference", dest="reference", action="store_false",
                   help="skip the stock FaceLandmarker's one-camera frames/s")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--out", help="also write the JSON result to this file")


def _pct(xs, q):
    if not xs:
        return None
    xs = sorted(xs)
    k = (len(xs) - 1) * q / 100.0
    lo = int(k)
    hi = min(lo + 1, len(xs) - 1)
    return round(xs[lo] + (xs[hi] - xs[lo]) * (k - lo), 2)


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), or what the platform says."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine() -> dict:
    cpu = cpu_model()
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "load_avg_1m_before": round(load[0], 2) if load else None}


CLOCK_TICKS = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--enable-unsafe-swiftshader", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU seconds of process ``pid`` (all its threads) so far; None once it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS      # utime, stime (fields 14, 15)


def descendants_cpu_seconds(root: int, exclude: set[int]) -> float:
    """CPU seconds of the processes below ``root`` that are alive now, without the subtrees of
    ``exclude`` (the audience browser: Playwright's driver, Chromium and its renderers)."""
    parent: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                parent[int(d.name)] = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                pass
    children: dict[int, list[int]] = {}
    for pid, pp in parent.items():
        children.setdefault(pp, []).append(pid)
    total, todo = 0.0, [c for c in children.get(root, []) if c not in exclude]
    while todo:
        pid = todo.pop()
        total += cpu_seconds(pid) or 0.0
        todo += [c for c in children.get(pid, []) if c not in exclude]
    return total


class Audience:
    """A headless Chromium on the audience page, counting the frames it receives (``ez3d.frames``)."""

    def __init__(self, url: str):
        try:
            from playwright import sync_api
        except ImportError:
            raise RuntimeError("--audience needs Playwright (the test set-up installs it: ./scripts/test)") from None
        if not os.path.exists(CHROMIUM):
            raise RuntimeError(f"--audience needs Chromium at {CHROMIUM} (apt-get install chromium)")
        self._pw = sync_api.sync_playwright().start()
        self._browser = self._pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        self.page = self._browser.new_page()
        self.page.goto(url)
        self.page.wait_for_function("window.ez3d && window.ez3d.avatar && window.ez3d.frames > 5", timeout=60000)

    def frames(self) -> int:
        return int(self.page.evaluate("ez3d.frames"))

    def close(self) -> None:
        try:
            self._browser.close()
        finally:
            self._pw.stop()


def reference_fps(seconds: float = 6.0, size=(640, 480)) -> dict:
    """The stock FaceLandmarker alone on one camera's frames of the built-in performer: VIDEO mode,
    blendshapes on, this thread only; frames/s over ``seconds`` (after 10 frames of warm-up)."""
    from ez3d.capture.performer.stage import Performer
    from ez3d.solver.core.tracking import FaceTracker

    perf = Performer()
    try:
        frames = [perf.frame(i * 3).left for i in range(60)]
    finally:
        perf.close()
    with FaceTracker(name="reference") as tr:
        for i in range(10):
            tr.predict(frames[i], i / 30.0)
        n, t0, c0 = 0, time.perf_counter(), time.process_time()     # MediaPipe works on threads of its own
        while time.perf_counter() - t0 < seconds:
            r = tr.predict(frames[n % len(frames)], (10 + n) / 30.0)
            n += 1
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"frames_per_s": round(n / wall, 2), "cpu_ms_per_frame": round(1000 * cpu / n, 2), "frames": n,
            "last_ok": bool(r.ok), "what": "stock FaceLandmarker, VIDEO mode, blendshapes on, 1 thread, 640x480 "
                                           "performer frames"}


def run_phase(fps: float, seconds: float, warmup: float, source: str | None, size, web: bool, log,
              tracker: str | None = None, audience: bool = False) -> dict:
    """Start capture + solver (+ web) at ``fps``; measure; stop them. Returns the phase's figures."""
    from ez3d.shared import topics as T
    from ez3d.shared.bus import Subscriber

    ports = {k: free_port() for k in ("frames_port", "solver_port", "snapshot_port", "rest_port", "web_port")}
    tmp = Path(tempfile.mkdtemp(prefix="ez3d-bench-solver-"))
    env = {**os.environ, **{f"EZ3D_{k.upper()}": str(v) for k, v in ports.items()}, "EZ3D_DATA_DIR": str(tmp / "data")}
    cap = [sys.executable, "-m", "ez3d", "capture", "--fps", str(fps), "--width", str(size[0]), "--height", str(size[1])]
    if source:
        cap += ["--source", source]
    cmds = {"capture": cap, "solver": [sys.executable, "-m", "ez3d", "solver"]}
    if tracker:
        cmds["solver"] += ["--tracker", tracker]
    if web:
        cmds["web"] = [sys.executable, "-m", "ez3d", "web"]
    procs, viewer = {}, None
    try:
        for name, argv in cmds.items():
            procs[name] = subprocess.Popen(argv, env=env, stdout=open(tmp / f"{name}.log", "w"),
                                           stderr=subprocess.STDOUT, start_new_session=True)
        rest = f"http://127.0.0.1:{ports['rest_port']}/api/status"
        end = time.monotonic() + 120
        while time.monotonic() < end:
            st = http_json(rest)
            if st and st.get("counters", {}).get("ok", 0) > 10:
                break
            dead = [n for n, p in procs.items() if p.poll() is not None]
            if dead:
                raise RuntimeError(f"{dead[0]} exited: " + (tmp / f"{dead[0]}.log").read_text()[-600:])
            time.sleep(0.5)
        else:
            raise RuntimeError("the solver solved nothing in 120 s: " + (tmp / "solver.log").read_text()[-600:])
        if audience and web:
            viewer = Audience(f"http://127.0.0.1:{ports['web_port']}/")
        time.sleep(warmup)
        sub = Subscriber(f"tcp://127.0.0.1:{ports['solver_port']}", [T.BLENDSHAPES], hwm=1000)
        cap_sub = Subscriber(f"tcp://127.0.0.1:{ports['frames_port']}", [T.status("capture")], hwm=10)
        before = http_json(rest) or {}
        cpu0 = {name: cpu_seconds(p.pid) for name, p in procs.items()}
        show_pids = {p.pid for p in procs.values()}
        if viewer:
            cpu0["audience"] = descendants_cpu_seconds(os.getpid(), show_pids)
        page0 = (viewer.frames(), time.monotonic()) if viewer else None
        lat, n, ok, first_cap, last_cap = [], 0, 0, None, None
        t_end = time.monotonic() + seconds
        t_start = None
        while time.monotonic() < t_end:
            m = sub.recv(100)
            c = cap_sub.recv(0)
            if c is not None:
                first_cap = first_cap or (time.monotonic(), c.header.get("published", 0))
                last_cap = (time.monotonic(), c.header.get("published", 0))
            if m is None:
                continue
            t_start = t_start or time.monotonic()
            n += 1
            ok += bool(m.header.get("ok"))
            lat.append((m.header["t_pub"] - m.header["t_capture"]) * 1000)
        span = time.monotonic() - (t_start or time.monotonic())
        cpu1 = {name: cpu_seconds(p.pid) for name, p in procs.items()}
        page_fps = None
        if viewer:
            cpu1["audience"] = descendants_cpu_seconds(os.getpid(), show_pids)
            page_fps = round((viewer.frames() - page0[0]) / (time.monotonic() - page0[1]), 2)
        after = http_json(rest) or {}
        sub.close()
        cap_sub.close()
        cap_rate = None
        if first_cap and last_cap and last_cap[0] > first_cap[0]:
            cap_rate = round((last_cap[1] - first_cap[1]) / (last_cap[0] - first_cap[0]), 2)

        def delta(key):
            return (after.get("drops", {}).get(key, 0) or 0) - (before.get("drops", {}).get(key, 0) or 0)

        stages = {k: {"p50": v.get("p50"), "p99": v.get("p99")} for k, v in (after.get("stages") or {}).items()}
        out = {"fps_target": fps, "capture_fps": cap_rate, "pairs_per_s": round(n / span, 2) if span > 0 else 0.0,
               "published": n, "ok_share": round(ok / n, 3) if n else 0.0,
               "latency_ms": {"p50": _pct(lat, 50), "p90": _pct(lat, 90), "p99": _pct(lat, 99),
                              "max": round(max(lat), 2) if lat else None, "n": len(lat)},
               "stages_ms": stages, "drops": {"superseded": delta("superseded"), "stale": delta("stale"),
                                              "gaps": delta("gaps")},
               "slowest_stage": max(((k, v["p50"] or 0) for k, v in stages.items() if k not in ("track", "preview")),
                                    key=lambda kv: kv[1], default=(None, 0))[0],
               "source": (after.get("calibration") or {}).get("source"),
               "tracker": (after.get("tracker") or {}).get("kind", tracker),
               "tracker_runtime": {side: {"runtime": t.get("runtime"), "measured_cpu_ms": t.get("runtime_cpu_ms")}
                                   for side, t in ((after.get("tracking") or {}).get("trackers") or {}).items()}}
        per_pair = {name: round(1000 * (cpu1[name] - cpu0[name]) / n, 2) if n and cpu0[name] is not None
                    and cpu1[name] is not None else None for name in cpu0}
        per_pair["all"] = round(sum(v for k, v in per_pair.items() if v is not None and k != "audience"), 2)
        out["cpu_ms_per_pair"] = per_pair
        if viewer:
            out["audience_frames_per_s"] = page_fps
        log(f"  {fps:g} fps asked: {out['pairs_per_s']} pairs/s, latency p50 {out['latency_ms']['p50']} ms "
            f"p99 {out['latency_ms']['p99']} ms, CPU {per_pair['all']} ms per pair"
            + (f", audience page {page_fps} frames/s" if viewer else ""))
        return out
    finally:
        if viewer:
            viewer.close()
        stop_group(procs.values(), 15)
        shutil.rmtree(tmp, ignore_errors=True)          # logs and data of the run (tails quoted on failure)


def run(args) -> int:
    log = (lambda s: print(s, file=sys.stderr, flush=True)) if args.json else (lambda s: print(s, flush=True))
    try:
        rates = [float(x) for x in str(args.fps).split(",") if x.strip()]
    except ValueError:
        print("--fps takes numbers separated by commas, e.g. 30,60", file=sys.stderr)
        return 2
    result = {"bench": "solver", "date": time.strftime("%Y-%m-%d %H:%M"), "machine": machine(),
              "size": [args.width, args.height], "web": not args.no_web,
              "command": "ez3d bench solver " + " ".join(sys.argv[3:] if len(sys.argv) > 3 else []), "phases": []}
    log(f"ez3d bench solver: {args.width}×{args.height}, capture + solver{'' if args.no_web else ' + web'}, "
        f"{args.seconds:g} s per rate, on {result['machine']['cores']} cores")
    for fps in rates:
        try:
            result["phases"].append(run_phase(fps, args.seconds, args.warmup, args.source,
                                              (args.width, args.height), not args.no_web, log,
                                              tracker=args.tracker, audience=args.audience))
        except RuntimeError as e:
            print(f"bench failed at {fps:g} fps: {e}", file=sys.stderr)
            return 1
    if args.reference:
        ref = reference_fps()
        result["reference"] = ref
        for ph in result["phases"]:
            ph["pairs_over_stock_one_camera"] = round(ph["pairs_per_s"] / ref["frames_per_s"], 3)
        log(f"  stock FaceLandmarker on one camera: {ref['frames_per_s']} frames/s "
            f"({ref['cpu_ms_per_frame']} ms CPU a frame)")
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(table(result))
    return 0


def table(result: dict) -> str:
    """The result as a Markdown table (what BENCHMARKS.md shows)."""
    rows = ["| capture fps | pairs/s | latency p50 ms | p99 ms | superseded | CPU ms/pair (capture, solver, web: all) "
            "| ÷ stock 1-camera fps | audience page fps | slowest stage |",
            "|---|---|---|---|---|---|---|---|---|"]
    for p in result["phases"]:
        c = p.get("cpu_ms_per_pair") or {}
        cpu = f"{c.get('capture')}, {c.get('solver')}, {c.get('web')}: {c.get('all')}"
        rows.append(f"| {p['fps_target']:g} | {p['pairs_per_s']} | {p['latency_ms']['p50']} | {p['latency_ms']['p99']} "
                    f"| {p['drops']['superseded']} | {cpu} | {p.get('pairs_over_stock_one_camera')} "
                    f"| {p.get('audience_frames_per_s')} | {p['slowest_stage']} |")
    if result.get("reference"):
        rows += ["", f"stock FaceLandmarker on one camera, same machine and run: "
                     f"{result['reference']['frames_per_s']} frames/s"]
    stages = ["decode", "track", "track_left", "track_right", "map68", "triangulate", "pose", "solve", "filter",
              "publish", "preview", "other"]
    rows += ["", "| stage (ms, p50 / p99) | " + " | ".join(f"{p['fps_target']:g} fps" for p in result["phases"]) + " |",
             "|---|" + "---|" * len(result["phases"])]
    for s in stages:
        cells = []
        for p in result["phases"]:
            v = p["stages_ms"].get(s) or {}
            cells.append(f"{v.get('p50')} / {v.get('p99')}")
        rows.append(f"| {s} | " + " | ".join(cells) + " |")
    return "\n".join(rows)
