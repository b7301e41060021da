"""Server time per app interaction on a 1,000,000-frame run (or 10M), and the map page's load.

1. Writes a synthetic run of ``--frames`` frames in ``--drives`` drives (default one per 5,000
   frames; ``testing.write_synthetic_run``; kept in ``--data-root`` for the next time) and
   opens it the way the app does (``RunAnalysis.from_run``: only the columns a view needs).
   First map paint, measured in a fresh process: open the run, the analysis, the map page's
   first computation (view, layer of the default threshold, road outlines, the curve point);
   with its peak resident memory (the whole measuring process, interactions included).
   Baseline in another fresh process (``--baseline``, default up to 2M frames): the same paint
   the way the app did before, the whole ``frames`` table into pandas. Goals: 1M ≤ 2 s, 10M
   ≤ 5 s and ≤ 4 GB resident.
2. Times what each interaction computes (median of ``--repeats``), through the same functions the
   pages call: a threshold move (flags, both Fig. 3 map layers, the curves at the budget), a budget
   move on the budget page (its fragment: curves + the operating point) and on the map page
   (layer (b)), a drive-filter change, and the Table 2 gain table. The budget page's threshold
   move is the whole page's analysis at a threshold never seen before; what it leaves to the
   background (evidence, warning metrics) is timed apart. Baseline in the same process: the
   learned head's and MC dropout's curves from scratch with the public ``failure_reduction``
   (one sort per call). Goal: ≤ 300 ms per interaction.
3. AppTest: the full script of each page on the same run (widgets, plotly/pydeck serialisation),
   each page in a fresh process: its opening, preset changes and five custom T_a moves.
4. Chromium (Playwright, /usr/bin/chromium): time from navigation to the map page's script
   finished and its map canvas drawn, on a fresh server (the page opens the run), again while
   the run's warm-up runs, and again after it. Goal: ≤ 5 s.
5. The why-and-where pages (hotspots, causes, episodes, the explorer's bands): per-run work
   once, then each interaction at a threshold and budget not seen before.

    nice python bench/bench_app.py [--frames 1000000] [--repeats 5] [--no-browser]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
sys.path.insert(0, str(REPO / "bench"))

from bench_metrics import median_time as timed  # noqa: E402  (median of repeats)


def load() -> str:
    return "load average %.1f" % os.getloadavg()[0]


def ms(s: float) -> str:
    return f"{s * 1000:8.1f} ms"


def main() -> int:
    from drivefail_app.allocator import keep_freed_memory

    keep_freed_memory()  # as app.py has the server do (every process here: paint and interactions)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1_000_000,
                    help="frames in the synthetic run (e.g. 100000 for a quick look)")
    ap.add_argument("--repeats", type=int, default=5, help="timings per interaction (median)")
    ap.add_argument("--data-root", default=str(Path(tempfile.gettempdir()) / "drivefail-bench-app"),
                    help="where the synthetic run is written and kept for the next time")
    ap.add_argument("--no-browser", action="store_true", help="skip the Chromium map-page load")
    ap.add_argument("--no-apptest", action="store_true", help="skip the whole-script AppTest timings")
    ap.add_argument("--drives", type=int, default=None, help="drives (default frames / 5000)")
    ap.add_argument("--baseline", choices=["auto", "yes", "no"], default="auto",
                    help="also time the first paint the old way (whole table in pandas); "
                         "auto: up to 2M frames")
    ap.add_argument("--paint", choices=["new", "old"], default=None, help=argparse.SUPPRESS)
    ap.add_argument("--apptest-page", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--run-id", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.paint:  # the child process of first_paint()
        return paint_child(args)
    if args.apptest_page:  # a child process of apptest()
        return apptest_page(Path(args.data_root), args.run_id, args.apptest_page, args.repeats)

    from drivefail_core.runs import open_run
    from drivefail_core.testing import write_synthetic_run

    run_id = f"bench-{args.frames}"
    root = Path(args.data_root)
    t0 = time.perf_counter()
    try:
        run = open_run(run_id, data_root=root)
        print(f"run {run_id}: reusing {run.path}")
    except Exception:
        n_drives = args.drives or max(1, args.frames // 5000)
        run = write_synthetic_run(root, run_id, n_frames=args.frames, n_drives=n_drives, seed=0)
        print(f"run {run_id}: written in {time.perf_counter() - t0:.1f} s to {run.path}")
    for other in (root / "runs").iterdir():  # the app should open on this run
        if other.name != run_id and not other.name.startswith("."):
            print(f"note: {other} is also under the data root")
    del run  # the measuring starts from a cold process
    first_paint(args, run_id, root)
    if args.baseline == "yes" or (args.baseline == "auto" and args.frames <= 2_000_000):
        first_paint(args, run_id, root, old=True)
    return 0


def first_paint(args, run_id: str, root: Path, old: bool = False) -> None:
    """Run the measurement in a fresh process (cold caches, its own peak memory)."""
    import subprocess

    cmd = [sys.executable, __file__, "--paint", "old" if old else "new", "--frames",
           str(args.frames), "--repeats", str(args.repeats), "--data-root", str(root)]
    cmd += ["--no-browser"] * args.no_browser + ["--no-apptest"] * args.no_apptest
    if old:
        cmd += ["--no-browser", "--no-apptest"]
    print(f"\n=== {'baseline: whole table in pandas' if old else 'out of core'} "
          f"(fresh process) ===", flush=True)
    subprocess.run(cmd, check=True)


def paint_child(args) -> int:
    import resource

    from drivefail_app.analysis import EVIDENCE_BUDGETS, RunAnalysis, with_current
    from drivefail_app.mapgrid import LAYOUT_POINTS
    from drivefail_core.constants import PAPER_THRESHOLDS, Threshold
    from drivefail_core.metrics import failure_reduction
    from drivefail_core.paper import PAPER_GAIN_BUDGETS
    from drivefail_core.runs import open_run

    run_id, root = f"bench-{args.frames}", Path(args.data_root)
    t_a, t_s = PAPER_THRESHOLDS[0]  # the app's default threshold (ViewState)
    print(f"({load()} at the start)")
    c0 = time.process_time()
    t0 = time.perf_counter()
    run = open_run(run_id, data_root=root)
    if args.paint == "old":
        ana = RunAnalysis(run.frames, run.hazard_heads)
    else:
        ana = RunAnalysis.from_run(run)
    t_open = time.perf_counter() - t0
    t1 = time.perf_counter()
    ana.map.view_centre(None)
    ana.map_layer(t_a, t_s, max_points=LAYOUT_POINTS["toggle"])
    ana.map.road_paths()
    ana.reduction_curves(t_a, t_s, [0.25], methods=("learned",))  # the page's sentence: learned
    t_paint = time.perf_counter() - t1
    cpu_paint = time.process_time() - c0
    rss_paint = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    print(f"{ana.n:,} frames, {len(ana.drive_ids)} drives, {len(run.columns)} columns in "
          f"{len(run.frame_files)} file(s)")
    print(f"  first map paint (server): {ms(t_open + t_paint)} = open {ms(t_open)} + map page "
          f"{ms(t_paint)}; CPU {ms(cpu_paint)} (all threads); peak RSS so far "
          f"{rss_paint:.2f} GB")
    if args.paint == "old":
        return 0
    t1 = time.perf_counter()
    ana.warm()  # what the app's background thread does next
    print(f"  background warm-up (sorts of the paper heads and MC, both grids): "
          f"{ms(time.perf_counter() - t1)}")

    # the paper's thresholds, each followed by one with no head of its own (nearest head)
    off_head = (Threshold(6.0, 2.5), Threshold(8.5, 4.0), Threshold(12.0, 6.0))
    thresholds = [th for pair in zip(PAPER_THRESHOLDS, off_head) for th in pair]
    state = {"i": 0}

    def next_threshold():
        state["i"] += 1
        return thresholds[state["i"] % len(thresholds)]

    def threshold_move_map():
        t_a, t_s = next_threshold()
        ana._flags.clear()  # a threshold never seen before: nothing cached for it
        ana.map_layer(t_a, t_s, max_points=10_000)
        ana.map_layer(t_a, t_s, budget=0.25, max_points=10_000)
        ana.reduction_curves(t_a, t_s, [0.25], methods=("learned",))  # as the map page

    # the budget page at a threshold never seen before: everything its script computes (curves
    # and their points over failures and onsets, the gain and headline tables with the current
    # threshold, the warning metrics and evidence asked without waiting); what the background
    # then works out is timed apart, and waited for before the next move
    never_seen = iter([Threshold(round(5.05 + 0.35 * i, 2), round(1.55 + 0.45 * (i % 9), 2))
                       for i in range(200)])
    page_thresholds = []

    def threshold_move_budget_page():
        th = next(never_seen)
        page_thresholds.append(th)
        ths = with_current(PAPER_THRESHOLDS, th)
        ana.reduction_curves(*th)
        ana.onset_curves(*th)
        ana.reduction_curves(*th, [0.25])
        ana.onset_curves(*th, [0.25])
        ana.gains(ths, PAPER_GAIN_BUDGETS)
        ana.headline_table(ths, EVIDENCE_BUDGETS)
        ana.warnings_soon(run.metrics, ths)
        ana.evidence(run.metrics, *th, wait=False)

    def background_done():
        t0 = time.perf_counter()
        while not ana.later_idle():
            time.sleep(0.01)
        return time.perf_counter() - t0

    budgets = iter(np.tile(np.linspace(0.05, 0.95, 19), 1000))

    def budget_move_budget_page():  # the curves' fragment, as the page calls it
        b = float(next(budgets))
        ana.reduction_curves(7, 3)
        ana.onset_curves(7, 3)
        ana.reduction_curves(7, 3, [b])
        ana.onset_curves(7, 3, [b])

    def budget_move_map():
        ana.map_layer(7, 3, budget=float(next(budgets)), max_points=10_000)

    drives = ana.drive_ids

    def drive_filter():
        sel = drives[: max(1, len(drives) // 3)]
        mask = ana.drive_mask(sel)
        ana.reduction_curves(7, 3, mask=mask)
        ana.map_layer(7, 3, mask=mask, max_points=10_000)

    def gain_table():
        ana.gain_table()

    cols = {t: ana.hazard_choice(*t).column for t in thresholds}

    def baseline_curves():  # no per-run cache: sort the two scores again on every move
        t_a, t_s = next_threshold()
        g = ana.flags(t_a, t_s)
        failure_reduction(ana.score(cols[(t_a, t_s)]), g, np.linspace(0, 1, 101))
        failure_reduction(ana.score("mc_score"), g, np.linspace(0, 1, 101))

    rows = [
        ("threshold move, map page (layers a, b + curve point)", threshold_move_map),
        ("threshold move, budget page (whole page, new threshold)", threshold_move_budget_page),
        ("budget move, budget page (fragment)", budget_move_budget_page),
        ("budget move, map page (layer b)", budget_move_map),
        ("drive filter (1/3 of drives): curves + map", drive_filter),
        ("gain table, 3 thresholds x 7 budgets", gain_table),
    ]
    print(f"\nanalysis per interaction (median of {args.repeats}, wall and CPU), goal <= 300 ms"
          f" ({load()}):")
    results = {}
    for name, fn in rows:
        if fn is threshold_move_budget_page:  # wall and CPU of the same moves; background apart
            walls, cpus, later = [], [], []
            for _ in range(args.repeats):
                t0, c0 = time.perf_counter(), time.process_time()
                fn()
                walls.append(time.perf_counter() - t0)
                cpus.append(time.process_time() - c0)
                later.append(background_done())
            results[name] = statistics.median(walls)
            print(f"  {name:<52} {ms(results[name])}   CPU {ms(statistics.median(cpus))}")
            print(f"    … then in the background (evidence, warning metrics): median "
                  f"{statistics.median(later):.1f} s ({', '.join(th.label for th in page_thresholds)})")
            continue
        results[name] = timed(fn, args.repeats)
        print(f"  {name:<52} {ms(results[name])}   CPU {ms(timed(fn, args.repeats, time.process_time))}")
    base = timed(baseline_curves, args.repeats)
    print(f"  {'baseline: two curves, public API, one sort each':<52} {ms(base)}")
    print(f"  peak RSS of this process (open, paint, warm-up, interactions): "
          f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20:.2f} GB")

    why_where(ana, thresholds, args.repeats)
    if not args.no_apptest:
        apptest(root, run_id, args.repeats)
    if not args.no_browser:
        browser_load(root, run_id)
    return 0


def why_where(ana, thresholds, repeats: int) -> None:
    """The why-and-where pages (issue 12): per-run work once, then what each interaction
    computes: a budget move at a threshold seen before, a move to a threshold never seen before
    (its failures, onsets and episodes made anew), the episode filter (a cached table)."""
    from drivefail_app import why
    from drivefail_core.triage import read_notes

    from drivefail_core.hotspots import CELLS_FILE, stored_road_cells

    if ana.run_path is not None:  # the first session on this run: the cells are made
        (ana.run_path / CELLS_FILE).unlink(missing_ok=True)
    ww = why.of(ana)
    t0 = time.perf_counter()
    ww.cells
    t_cells = time.perf_counter() - t0
    t0 = time.perf_counter()
    ww.conditions
    t_cond = time.perf_counter() - t0
    print(f"\nwhy and where, per run once: road cells {ms(t_cells)}; condition labels {ms(t_cond)}")
    if ana.run_path is not None:
        t0 = time.perf_counter()
        stored_road_cells(ana.run_path, ana.frames["lat"], ana.frames["lon"], ana.frames_stamp)
        print(f"  road cells in a later session (kept in the run folder): "
              f"{ms(time.perf_counter() - t0)}")
    budgets = iter(np.tile(np.linspace(0.05, 0.95, 91), 1000))
    # a threshold move goes to a threshold never seen before (its failures, onsets, episodes
    # made anew); a budget move stays at [7°, 3 km/h], seen before (only the alarms change)
    new_thresholds = iter([(t_a, t_s) for t_s in (1.5, 2.5, 3.5, 4.5, 6.0)
                           for t_a in (4.5, 5.5, 6.5, 8.0, 9.0, 11.0, 13.0)])
    steady = (7.0, 3.0)

    def threshold_move():
        return next(new_thresholds), 0.25

    def budget_move():
        return steady, round(float(next(budgets)), 4)

    def hotspots(move):
        th, b = move()
        why.hotspot_display(ww.hotspots(th, b), "failing frames")

    def causes(move):
        th, b = move()
        why.cause_display(ww.causes(th, b))

    def episodes(move):  # as the page: the sentence, the filter, the first EPISODE_ROWS shown
        th, b = move()
        why.episode_sentence(ww.episode_list(th, b))
        why.episode_display(ww.listed_episodes(th, b, {})[1], {})

    for page in (hotspots, causes, episodes):
        page(lambda: (steady, 0.25))  # the page opened once at the steady threshold

    ww.episode_list(thresholds[0], 0.25)

    def episodes_filter():
        notes = read_notes(Path(tempfile.gettempdir()))  # no notes folder: the empty case
        why.episode_display(ww.listed_episodes(thresholds[0], 0.25, notes, which="missed",
                                               min_duration_s=0.5)[1], notes)

    def explorer_bands():
        rows = ana.drive_rows(ana.drive_ids[0])
        why.band_image(*ww.bands(thresholds[0], 0.25, rows), cursor=10)
        ww.likely_cause(thresholds[0], 0.25, int(rows[10]))

    print(f"why and where per interaction (median of {repeats}), goal <= 300 ms:")
    for name, fn in (("hotspots: budget move", lambda: hotspots(budget_move)),
                     ("hotspots: move to a new threshold", lambda: hotspots(threshold_move)),
                     ("causes: budget move (intervals of the rows shown)", lambda: causes(budget_move)),
                     ("causes: move to a new threshold", lambda: causes(threshold_move)),
                     ("episodes: budget move", lambda: episodes(budget_move)),
                     ("episodes: move to a new threshold", lambda: episodes(threshold_move)),
                     ("episodes: a filter change", episodes_filter),
                     ("explorer: bands + likely cause", explorer_bands)):
        print(f"  {name:<52} {ms(timed(fn, repeats))}")


APPTEST_PAGES = ("map", "budget", "explorer", "overview", "hotspots", "causes", "episodes")


def apptest(root: Path, run_id: str, repeats: int) -> None:
    """Whole-script server time per page with AppTest (includes chart serialisation), each page
    in a process of its own: timed after other pages, a page would find the flags and onsets
    they made at the same thresholds, and open at the last one."""
    import subprocess

    print("\nAppTest, whole script per rerun (server time incl. widgets and chart JSON; "
          "scripts compiled once, as the server does; each page in a fresh process):", flush=True)
    for page in APPTEST_PAGES:
        subprocess.run([sys.executable, __file__, "--apptest-page", page, "--data-root",
                        str(root), "--run-id", run_id, "--repeats", str(repeats)], check=True)


def apptest_page(root: Path, run_id: str, page_name: str, repeats: int) -> int:
    """One page of :func:`apptest`: open the app, wait for the run's warm-up, open the page,
    time ``repeats`` preset changes, then five custom T_a moves this process has not seen."""
    import threading

    import streamlit.testing.v1.app_test as app_test
    import streamlit.testing.v1.local_script_runner as local_script_runner
    from streamlit.runtime.scriptrunner.script_cache import ScriptCache
    from streamlit.testing.v1 import AppTest

    from drivefail_app.state import PRESETS
    from drivefail_app import PAGE_FILES

    # AppTest compiles app.py and the page anew on every run (a fresh ScriptCache each time:
    # 60–200 ms); the server keeps one for its life, so the bench does too
    shared = ScriptCache()
    app_test.ScriptCache = local_script_runner.ScriptCache = lambda: shared
    os.environ["DRIVEFAIL_DATA_ROOT"] = str(root)

    def warm_up() -> float:  # a run's warm-up thread (sorts, grids, columns read ahead)
        t0 = time.perf_counter()
        while any(t.name.startswith("warm-") for t in threading.enumerate()):
            time.sleep(0.2)
        return time.perf_counter() - t0

    def background() -> None:  # the background's evidence: waited for, not timed
        while any("in the background" in e.value for e in (*at.info, *at.caption)):
            time.sleep(0.5)
            at.run()

    at = AppTest.from_file(str(REPO / "app.py"), default_timeout=600)
    at.query_params["run"] = run_id
    t0 = time.perf_counter()
    at.run()
    load = time.perf_counter() - t0
    warm = warm_up()
    if page_name == APPTEST_PAGES[0]:
        print(f"  {'first load (cold caches), overview':<52} {ms(load)}")
        print(f"  {'… then the warm-up thread, until done':<52} {ms(warm)}")
    at.switch_page(PAGE_FILES[page_name])
    t0 = time.perf_counter()
    at.run()
    first = time.perf_counter() - t0
    background()
    warm_up()  # a run the page opened itself (the compare page's B)

    def rerun_after(widget, value) -> float:
        """Set ``widget()`` to ``value`` and time the rerun (what it leaves to the background
        is then waited for, not timed)."""
        widget().set_value(value)
        t0 = time.perf_counter()
        at.run()
        took = time.perf_counter() - t0
        background()
        assert not at.exception, [e.value for e in at.exception]
        return took
    presets = list(PRESETS)[1:] + list(PRESETS)[:1]  # a change each time
    times = [rerun_after(lambda: at.radio(key="w_preset"), presets[i % len(presets)])
             for i in range(repeats)]
    print(f"  {page_name + ': open / preset change (median)':<52} {ms(first)} / "
          f"{ms(statistics.median(times))}")
    # custom thresholds, each new to this process
    moves = [rerun_after(lambda: at.slider(key="w_t_a"), t_a) for t_a in (6.5, 8.5, 11.5, 7.5, 9.5)]
    print(f"  {page_name + ': T_a slider to a custom threshold (median)':<52} "
          f"{ms(statistics.median(moves))}  [{' '.join(f'{m * 1000:.0f}' for m in moves)} ms]",
          flush=True)
    return 0


def browser_load(root: Path, run_id: str) -> None:
    from drivefail_app.browser import CHROMIUM, READY, browser, streamlit_server

    if not Path(CHROMIUM).exists():
        print(f"\nChromium: {CHROMIUM} missing, skipped")
        return
    print("\nChromium (headless, software GL): navigation → script done + map canvas drawn, each "
          "page in a fresh browser context (nothing cached); server CPU in brackets")
    with streamlit_server(root) as url, browser() as b:
        server = _server_pid(url)

        def load(path: str, context=None) -> tuple[float, float, float]:
            page = (context.new_page() if context is not None
                    else b.new_page(viewport={"width": 1500, "height": 1000}))
            c0 = _cpu_s(server)
            t0 = time.perf_counter()
            page.goto(f"{url}/{path}")
            page.wait_for_selector(READY, timeout=600_000)
            script = time.perf_counter() - t0
            if "failure_map" in path:  # done = script finished and the map drawn
                page.wait_for_selector(f"{READY} [data-testid='stDeckGlJsonChart'] canvas",
                                       timeout=120_000)
            dt = time.perf_counter() - t0
            page.close()
            return dt, script, _cpu_s(server) - c0

        def show(label: str, path: str, goal: bool = False) -> None:
            dt, script, cpu = load(path)
            print(f"  {label:<58} {dt:6.2f} s (script done {script:5.2f} s; server CPU "
                  f"{cpu:5.2f} s)" + ("  (goal <= 5 s)" if goal else ""))
        # a fresh server: this page opens the run (what the first person to open it waits for)
        show("map page, cold: it opens the run", f"failure_map?run={run_id}", goal=True)
        show("map page again, the run's warm-up beside it", f"failure_map?run={run_id}")
        waited = _wait_idle(server)
        show(f"map page again, warm-up done ({waited:.0f} s later)", f"failure_map?run={run_id}",
             goal=True)
        # a person coming back: the same browser context, its HTTP cache holding the frontend
        ctx = b.new_context(viewport={"width": 1500, "height": 1000})
        for label in ("map page, one browser context: first",
                      "map page, one browser context: again"):
            dt, script, cpu = load(f"failure_map?run={run_id}", ctx)
            print(f"  {label:<58} {dt:6.2f} s (script done {script:5.2f} s; server CPU "
                  f"{cpu:5.2f} s)")
        ctx.close()
        show("map page, side by side", f"failure_map?run={run_id}&layout=side")
        show("baseline: overview page (no map)", f"?run={run_id}")
    # the entry point's share of a cold load: fresh servers, `streamlit run app.py` (the pages'
    # imports in the first page) against serve.py (imported before the server listens), alternated
    print("  cold map page by entry point (fresh server each; its start-up to listening in brackets):")
    times: dict[str, list] = {"app.py": [], "serve.py": []}
    for entry in ("app.py", "serve.py", "serve.py", "app.py"):
        t_start = time.perf_counter()
        with streamlit_server(root, app=REPO / entry) as url, browser() as b:
            up = time.perf_counter() - t_start
            page = b.new_page(viewport={"width": 1500, "height": 1000})
            t0 = time.perf_counter()
            page.goto(f"{url}/failure_map?run={run_id}")
            page.wait_for_selector(f"{READY} [data-testid='stDeckGlJsonChart'] canvas",
                                   timeout=600_000)
            times[entry].append((time.perf_counter() - t0, up))
            page.close()
    for entry, v in times.items():
        print(f"    {'streamlit run ' + entry:<56} "
              + ", ".join(f"{dt:5.2f} s ({up:4.2f} s)" for dt, up in v))


def _server_pid(url: str) -> int | None:
    """The pid of the ``streamlit run`` serving ``url`` (its port in the command line)."""
    port = url.rsplit(":", 1)[1]
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"streamlit" in b" ".join(cmd) and port.encode() in cmd:
            return int(pid)
    return None


def _cpu_s(pid: int | None) -> float:
    """User + system CPU seconds of process ``pid`` so far (NaN where /proc cannot tell)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, TypeError, ValueError, IndexError):
        return float("nan")


def _wait_idle(pid: int | None, quiet_cpu_s: float = 0.05, limit_s: float = 300.0) -> float:
    """Wait until process ``pid`` used under ``quiet_cpu_s`` of CPU in a second (its background
    work done); the seconds waited."""
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < limit_s:
        c0 = _cpu_s(pid)
        time.sleep(1.0)
        if not _cpu_s(pid) - c0 >= quiet_cpu_s:  # NaN (no /proc): stop waiting
            break
    return time.perf_counter() - t0


if __name__ == "__main__":
    sys.exit(main())
