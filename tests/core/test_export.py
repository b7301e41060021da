"""`drivefail report RUN --html FILE`: one self-contained, escaped HTML report whose figures are
those of the public API (issue 12, part 6)."""
from __future__ import annotations

import re
import subprocess
import sys

from drivefail_core import open_run
from drivefail_core.causes import cause_sentence, cause_table, condition_columns
from drivefail_core.failures import FailureFrames
from drivefail_core.hotspots import hotspot_table, road_cells
from drivefail_core.testing import write_synthetic_run
from drivefail_core.triage import episode_table, update_note

HOSTILE = "<script>alert(1)</script>"


def test_html_report_is_self_contained_escaped_and_right(tmp_path, repo):
    drives = [f"{HOSTILE}", "<img src=x onerror=alert(2)>"]
    write_synthetic_run(tmp_path, "r", n_frames=1600, n_drives=2, seed=5, drive_names=drives,
                        meta={"source": "<b>src</b>"})
    run = open_run("r", data_root=tmp_path)
    ff = FailureFrames.of_run(run, (7.0, 3.0), 0.25)
    eps = episode_table(ff)
    e = eps.iloc[0]
    update_note(run.path, e["key"], drive_id=e["drive_id"], frame=int(e["frame"]),
                add_tags=["<u>tag</u>"], note="</td><script>bad()</script>")
    out = tmp_path / "report.html"
    res = subprocess.run([sys.executable, "-m", "drivefail_core.cli", "--data-root", str(tmp_path),
                          "report", "r", "--html", str(out), "--ta", "7", "--ts", "3"],
                         capture_output=True, text=True, cwd=repo)
    assert res.returncode == 0, res.stderr
    text = out.read_text(encoding="utf-8")
    assert "<script" not in text and "<img src=x" not in text and "<u>" not in text
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in text and "&lt;u&gt;tag&lt;/u&gt;" in text
    # nothing fetched: no src/href to anything but data URIs, no url(), no @import
    refs = re.findall(r"""(?:src|href)\s*=\s*['"]([^'"]*)""", text)
    assert refs and all(r.startswith("data:image/png;base64,") for r in refs)
    assert "url(" not in text and "@import" not in text
    table = hotspot_table(ff, road_cells(run.frames["lat"], run.frames["lon"]))
    top = table.iloc[0]
    assert f"<td class=\"t\">{top['cell']}</td><td class=\"\">{int(top['failing_frames'])}</td>" in text
    import html
    causes = cause_table(ff, condition_columns(run.frames), intervals=False)
    assert html.escape(cause_sentence(causes), quote=True) in text
    assert f"{len(eps):,} failure episodes, {int(eps['warned'].sum()):,} warned" in text
