"""Take the committed screenshots of every app page (docs/screenshots/*.png).

    python bench/screenshots.py [--data-root data] [--run demo] [--out docs/screenshots]

Starts ``streamlit run app.py`` on the data root, opens each page in headless Chromium
(/usr/bin/chromium via Playwright) and saves a full-page PNG per page. Without a run under the
data root it writes a small synthetic one (with video) to a temp folder first. Fails if any page
shows an exception box.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

from browser_util import PAGES, browser, streamlit_server, visit  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-root", default=str(REPO / "data"))
    ap.add_argument("--run", default=None, help="run id to show (default: the newest)")
    ap.add_argument("--out", default=str(REPO / "docs" / "screenshots"))
    ap.add_argument("--width", type=int, default=1500)
    args = ap.parse_args()

    from drivefail_core.runs import list_runs
    from drivefail_core.testing import write_synthetic_run

    root = Path(args.data_root)
    tmp = None
    if not [r for r in list_runs(root) if r.ok]:
        tmp = tempfile.TemporaryDirectory(prefix="drivefail-shots-")
        root = Path(tmp.name)
        print(f"no run under {args.data_root}: writing a synthetic one to {root}")
        write_synthetic_run(root, "synthetic", n_frames=9600, n_drives=6, with_video=True,
                            video_size=(320, 180))
    query = f"?run={args.run}" if args.run else ""
    out = Path(args.out)
    failed = False
    with streamlit_server(root) as url, browser() as b:
        page = b.new_page(viewport={"width": args.width, "height": 1000})
        for path, name in PAGES.items():
            errors = visit(page, f"{url}/{path}{query}", out / f"{name}.png", settle_ms=3000)
            print(f"{name:<16} {'OK' if not errors else 'EXCEPTION: ' + errors[0][:200]}"
                  f"  → {out / (name + '.png')}")
            failed |= bool(errors)
    if tmp:
        tmp.cleanup()
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
