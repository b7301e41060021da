"""Building the demo in the background, for the app's "Build the demo" page.

The build (``pipeline.build_demo``) runs in a child process, so a long CPU-bound job never
holds the server's interpreter: every other session stays responsive. Progress comes back as
lines ``@@progress <json>`` on the child's stdout; everything else it prints is kept as the log.
A build that succeeds records how long it took in ``<data root>/.drivefail-last-build.json``
(:func:`last_build`), which the app's first-run page quotes.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from collections import deque
from pathlib import Path

MARK = "@@progress "
LAST_BUILD = ".drivefail-last-build.json"


def last_build(data_root) -> dict | None:
    """The last successful build's record under ``data_root`` (``elapsed_s``, ``finished``
    (ISO time), ``cpus``), or None when none was recorded or the file is unreadable."""
    try:
        rec = json.loads((Path(data_root) / LAST_BUILD).read_text())
        elapsed = float(rec["elapsed_s"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if not (elapsed >= 0 and elapsed < 1e7):
        return None
    cpus = rec.get("cpus")
    return {"elapsed_s": elapsed, "finished": str(rec.get("finished") or ""),
            "cpus": int(cpus) if isinstance(cpus, int) and cpus > 0 else None}


def record_build(data_root, elapsed_s: float) -> None:
    """Write the record :func:`last_build` reads (atomically)."""
    from .atomic import write_json

    write_json(Path(data_root) / LAST_BUILD, {
        "elapsed_s": round(float(elapsed_s), 1), "cpus": os.cpu_count(),
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime())})


class DemoBuild:
    """One background ``build_demo`` for one data root (start once, poll ``snapshot()``)."""

    def __init__(self, data_root, force: bool = False, command: list[str] | None = None):
        """``command``: the child to run instead of ``python -m drivefail_core.jobs <root>``
        (tests use a stand-in that prints progress lines)."""
        self.data_root = Path(data_root)
        self.force = force
        self.command = command
        self._lock = threading.Lock()
        self._proc: subprocess.Popen | None = None
        self.stage = "waiting"
        self.fraction = 0.0
        self.log: deque[str] = deque(maxlen=40)
        self.started: float | None = None
        self.finished: float | None = None
        self.returncode: int | None = None

    @property
    def running(self) -> bool:
        return self._proc is not None and self.returncode is None

    def start(self) -> None:
        with self._lock:
            if self.running:
                return
            self.stage, self.fraction, self.returncode, self.finished = "starting", 0.0, None, None
            self.log.clear()
            self.started = time.time()
            env = dict(os.environ, PYTHONUNBUFFERED="1")
            cmd = self.command or ([sys.executable, "-m", "drivefail_core.jobs", str(self.data_root)]
                                   + (["--force"] if self.force else []))
            self._proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                          text=True, env=env)
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        proc = self._proc
        for line in proc.stdout:
            line = line.rstrip("\n")
            if line.startswith(MARK):
                try:
                    msg = json.loads(line[len(MARK):])
                    with self._lock:
                        self.stage = str(msg.get("stage", self.stage))
                        self.fraction = float(min(max(msg.get("fraction", 0.0), 0.0), 1.0))
                except (ValueError, TypeError):
                    pass
            elif line.strip():
                with self._lock:
                    self.log.append(line)
        rc = proc.wait()
        finished = time.time()
        if rc == 0:  # say how long it took, for the next first-run page
            try:
                record_build(self.data_root, finished - self.started)
            except OSError:
                pass
        with self._lock:
            self.returncode = rc
            self.finished = finished
            if rc == 0:
                self.stage, self.fraction = "done", 1.0

    def wait(self, timeout_s: float | None = None) -> int | None:
        """Block until the child and its reader are done (scripts and tests)."""
        deadline = None if timeout_s is None else time.time() + timeout_s
        while self.running and (deadline is None or time.time() < deadline):
            time.sleep(0.05)
        return self.returncode

    def cancel(self) -> None:
        with self._lock:
            if self.running:
                self._proc.terminate()

    def snapshot(self) -> dict:
        with self._lock:
            return {"running": self.running, "stage": self.stage, "fraction": self.fraction,
                    "returncode": self.returncode, "log": list(self.log),
                    "elapsed_s": (self.finished or time.time()) - self.started
                    if self.started else 0.0}


def _main(argv: list[str]) -> int:
    from .errors import DrivefailError
    from .pipeline import build_demo

    def progress(stage, fraction):
        print(MARK + json.dumps({"stage": str(stage), "fraction": float(fraction)}), flush=True)

    try:
        build_demo(argv[0], force="--force" in argv[1:], progress=progress)
    except DrivefailError as e:
        print(f"drivefail: error: {e}", flush=True)
        return 1
    return 0


if __name__ == "__main__":  # pragma: no cover - the child process
    sys.exit(_main(sys.argv[1:]))
