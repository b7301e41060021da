"""Hotspots, causes, episodes and notes (issue 12): every figure against a brute-force
recomputation with the public API (docs/evaluation.md, "Why and where")."""
from __future__ import annotations

import copy
import json
import threading

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings, strategies as st

from drivefail_core import (budget_threshold, cluster_bootstrap, episodes, failure_flags,
                            fresh_onsets, onset_recall, onset_recall_interval)
from drivefail_core.causes import (unique_codes, cause_sentence, cause_table, condition_columns,
                                   derived_attributes, likely_cause, likely_causes,
                                   top_conditions)
from drivefail_core import causes as causes_module
from drivefail_core.errors import BadDataError, DrivefailError
from drivefail_core.failures import FailureFrames, head_column
from drivefail_core.hotspots import road_cells, hotspot_table
from drivefail_core.rates import lift, wilson_interval
from drivefail_core.testing import synthetic_frames, synthetic_heads
from drivefail_core.triage import (EPISODE_COLUMNS, LIST_COLUMNS, episode_key, episode_list,
                                   episode_table, notes_json, parse_episode_key, read_notes,
                                   update_note)

TH = (5.0, 2.0)


@pytest.fixture(scope="module")
def frames():
    return synthetic_frames(6000, 4, seed=3)


@pytest.fixture(scope="module")
def ff(frames):
    return FailureFrames(frames, TH, head_column(synthetic_heads(), TH), 0.25)


def test_wilson_known_values():
    lo, hi = wilson_interval(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = wilson_interval(np.array([0, 3]), np.array([0, 3]))
    assert np.isnan(lo[0]) and hi[1] == 1.0 and lo[1] == pytest.approx(0.4385, abs=1e-4)
    assert lift(0.3, 0.1) == pytest.approx(3.0) and np.isnan(lift(0.3, 0.0))


def test_failure_frames_match_public_api(frames, ff):
    g = failure_flags(frames.steer_deg, frames.steer_pred_deg, frames.speed_kmh,
                      frames.speed_pred_kmh, *TH)
    assert np.array_equal(ff.g, g)
    assert np.array_equal(ff.onsets, fresh_onsets(g, frames.drive_id))
    cut = budget_threshold(frames[ff.column], 0.25)
    assert np.array_equal(ff.alarms, frames[ff.column].to_numpy() >= cut)
    with pytest.raises(BadDataError):
        FailureFrames(pd.concat([frames.iloc[:10], frames.iloc[3000:3010], frames.iloc[10:20]]),
                      TH, None, 0.25)


@pytest.mark.parametrize("t_a, t_s", [(5.0, 2.0), (1.0, 20.0), (40.0, 0.5)])
def test_worst_row_of_every_cell_is_its_first_largest_ratio(frames, t_a, t_s):
    """The per-cell maxima made once per run give, at any threshold, the cell's first frame with
    the largest max(|A−Â|/T_a, |S−Ŝ|/T_s) — the budget and threshold shared by at_budget."""
    f = frames.copy()
    f["speed_pred_kmh"] = f["speed_kmh"] + np.round(f["speed_pred_kmh"] - f["speed_kmh"])  # ties
    base = FailureFrames(f, (t_a, t_s), head_column(synthetic_heads(), (t_a, t_s)), 0.1)
    cells = road_cells(f.lat, f.lon, use_h3=False)
    for ff in (base, base.at_budget(0.4)):
        table = hotspot_table(ff, cells).set_index("cell")
        ratio = ff.error_ratio()
        for code, cell in enumerate(cells.ids):
            rows = np.flatnonzero(cells.codes == code)
            if len(rows):
                assert table.at[cell, "worst_row"] == rows[np.argmax(ratio[rows])]
    again = FailureFrames(f, (t_a, t_s), base.column, 0.4)
    pd.testing.assert_frame_equal(hotspot_table(base.at_budget(0.4), cells),
                                  hotspot_table(again, cells))


@pytest.mark.parametrize("use_h3", [True, False])
def test_hotspots_brute_force(frames, ff, use_h3):
    cells = road_cells(frames.lat, frames.lon, use_h3=use_h3)
    assert cells.kind == ("h3" if use_h3 else "grid")
    table = hotspot_table(ff, cells)
    cell = np.array(cells.ids, dtype=object)[cells.codes]
    df = pd.DataFrame({"cell": cell, "g": ff.g, "drive": frames.drive_id})
    by = df.groupby("cell")
    assert table.set_index("cell")["frames"].to_dict() == by.size().to_dict()
    assert table.set_index("cell")["failing_frames"].to_dict() == by["g"].sum().to_dict()
    assert table.set_index("cell")["drives"].to_dict() == by["drive"].nunique().to_dict()
    # passes by a loop over frames
    passes, failing_passes = {}, {}
    prev = None
    for i, (c, g, d) in enumerate(zip(cell, ff.g, frames.drive_id)):
        if (c, d) != prev:
            passes[c] = passes.get(c, 0) + 1
            failing_passes[c] = failing_passes.get(c, 0)
            counted = False
        if g and not counted:
            failing_passes[c] += 1
            counted = True
        prev = (c, d)
    assert table.set_index("cell")["passes"].to_dict() == passes
    assert table.set_index("cell")["failing_passes"].to_dict() == failing_passes
    top = table.iloc[0]
    assert top.rate_lo == table.rate_lo.max()   # ranked by the failure rate's low end
    assert (table.rate_lo.diff().dropna() <= 0).all()
    # its interval has the passes as the sample size; the pass rate's, the passes too
    assert (top.rate_lo, top.rate_hi) == pytest.approx(
        wilson_interval(top.failure_rate * top.passes, top.passes))
    assert (top.pass_lo, top.pass_hi) == pytest.approx(
        wilson_interval(top.failing_passes, top.passes))
    assert top.lift == pytest.approx(top.failure_rate / ff.g.mean())
    # warned: onset recall 2 s ahead of the onsets in the cell
    in_cell = cell == top.cell
    if top.onsets:
        assert top.warned_share == pytest.approx(
            onset_recall(ff.alarms, ff.onsets & in_cell, frames.drive_id, 8))
    assert top.episodes == int(in_cell[episodes(ff.g, frames.drive_id)[0]].sum())
    w = int(top.worst_row)
    assert in_cell[w] and ff.error_ratio()[w] == ff.error_ratio()[in_cell].max()
    assert table.failing_frames.sum() == ff.g.sum()
    poly = cells.boundary(cells.ids.index(top.cell))
    assert len(poly) >= 4 and all(np.isfinite(p).all() for p in poly)


def test_tables_at_another_budget_equal_a_fresh_computation(frames):
    """What the app keeps per threshold (FailureFrames.at_budget, the cause table's threshold
    part, the values' rankings and drive resamples) gives the numbers of a fresh computation."""
    from drivefail_core.causes import EncodedConditions

    enc = EncodedConditions(condition_columns(frames))
    base = FailureFrames(frames, TH, head_column(synthetic_heads(), TH), 0.1)
    cause_table(base, enc, n_boot=30)  # fills the caches at 10 %
    for b in (0.4, 0.1, 0.25):
        kept = base.at_budget(b)
        fresh = FailureFrames(frames, TH, base.column, b)
        assert np.array_equal(kept.alarms, fresh.alarms) and np.array_equal(kept.lead, fresh.lead)
        pd.testing.assert_frame_equal(cause_table(kept, enc, n_boot=30),
                                      cause_table(fresh, condition_columns(frames), n_boot=30))


def test_cause_reductions_break_the_runs_reduction_down(frames):
    """Per attribute, the values' alarmed failing frames add up to the run's: the reduction is
    the run's handover (its alarms, the top b of all frames) seen per value, at every budget
    and threshold, whichever head scores it."""
    for th in [(5.0, 2.0), (6.5, 2.5), (10.0, 5.0)]:
        col = head_column(synthetic_heads(), th)
        for b in (0.1, 0.25, 0.4):
            ff = FailureFrames(frames, th, col, b)
            cond = condition_columns(frames)
            table = cause_table(ff, cond, intervals=False)
            caught = ff.g & (frames[col].to_numpy() >= budget_threshold(frames[col].to_numpy(), b))
            assert np.array_equal(caught, ff.g & ff.alarms)
            for attr, rows in table.groupby("attribute"):
                fails = rows[rows.failing_frames > 0]
                labelled = (cond[attr].astype(str) != "").to_numpy()  # "" (unknown): no row
                assert (fails.reduction * fails.failing_frames).sum() == pytest.approx(
                    caught[labelled].sum())
            assert table.attrs["n_failing"] == int(ff.g.sum())


@pytest.mark.parametrize("few_values", [None, 0], ids=["bin-per-value", "column-per-asked-value"])
def test_causes_brute_force(frames, ff, few_values, monkeypatch):
    """Every figure of the cause table against a recount; the intervals against the generic
    drive bootstrap, through both ways of counting per (value, drive)."""
    if few_values is not None:
        monkeypatch.setattr(causes_module, "FEW_VALUES", few_values)
    ff = copy.copy(ff)
    ff.per_threshold = {}  # nothing kept from the other parametrisation's counts
    cond = condition_columns(frames)
    assert {"scene_weather", "speed_band", "steer_band", "gps_curvature", "drive"} <= set(cond)
    table = cause_table(ff, cond, n_boot=50)
    base = ff.g.mean()
    assert table.attrs["base_rate"] == pytest.approx(base)
    assert list(table["lift"].dropna()) == sorted(table["lift"].dropna(), reverse=True)
    for r in table.itertuples():
        sel = (cond[r.attribute].astype(str) == r.value).to_numpy()
        assert r.frames == sel.sum() and r.failing_frames == ff.g[sel].sum()
        assert r.failure_rate == pytest.approx(ff.g[sel].mean())
        if r.failing_frames:
            mine = ff.g & sel
            alarmed = frames[ff.column].to_numpy() >= budget_threshold(
                frames[ff.column].to_numpy(), 0.25)
            assert r.reduction == pytest.approx(alarmed[mine].sum() / mine.sum())

            def share(rows, _segment, mine=mine):  # the value's failing frames alarmed
                n = mine[rows].sum()
                return alarmed[rows][mine[rows]].mean() if n else np.nan
            assert r.reduction_lo <= r.reduction + 1e-9 <= r.reduction_hi + 2e-9
            assert (r.reduction_lo, r.reduction_hi) == pytest.approx(
                cluster_bootstrap(share, frames.drive_id.to_numpy(), n_boot=50))
        if r.onsets:
            assert r.onset_recall == pytest.approx(
                onset_recall(ff.alarms, ff.onsets & sel, frames.drive_id, 8))
            assert r.recall_lo <= r.onset_recall + 1e-9 <= r.recall_hi + 2e-9
            lo, hi = onset_recall_interval(ff.alarms, ff.onsets & sel, frames.drive_id, 8,
                                           n_boot=50)
            assert (r.recall_lo, r.recall_hi) == pytest.approx((lo, hi))
    # the weather of each drive is one value: its rows cover all frames
    w = table[table.attribute == "scene_weather"]
    assert w.frames.sum() == len(frames)
    sentence = cause_sentence(table)
    top = top_conditions(table)
    for r in top.itertuples():
        assert r.rate_lo > base and r.attribute != "drive"
        assert f"{r.attribute} = {r.value}" in sentence and f"{r.failure_rate:.1%}" in sentence
    picks = [0, 10, 1500, 3000, 4000, 5999]
    causes = likely_cause(table, cond, picks)
    named = 0
    for (a, v, lv), row in zip(causes, picks):
        lifts = [table[(table.attribute == c) & (table.value == str(cond[c].iat[row]))].lift.iat[0]
                 for c in cond if c.startswith("scene_")]
        above = [x for x in lifts if x > 1]
        if not above:
            assert (a, v) == ("", "") and np.isnan(lv)
            continue
        named += 1
        assert a.startswith("scene_") and str(cond[a].iat[row]) == v
        assert lv == pytest.approx(max(above))
    assert named


def test_derived_without_scenes():
    f = synthetic_frames(800, 2, seed=1, scenes=False)
    f["scene_dist_to_intersection_m"] = np.linspace(0, 200, len(f))
    d = derived_attributes(f)
    assert set(d) == {"speed_band", "steer_band", "gps_curvature", "junction", "drive"}
    assert d["junction"].iat[0] == "0–10 m to junction" and d["junction"].iat[-1] == "≥ 80 m to junction"
    f = f.drop(columns=["scene_dist_to_intersection_m"])
    ff = FailureFrames(f, TH, None, 0.25)
    t = cause_table(ff, condition_columns(f))
    assert t.reduction.isna().all() and not t.ground_truth.any()
    (a, v, lv), = likely_cause(t, condition_columns(f), [0])
    assert (a, v) == ("", "") and np.isnan(lv)


def test_episode_table_brute_force(frames, ff):
    cond = condition_columns(frames)
    cells = road_cells(frames.lat, frames.lon)
    ep = episode_table(ff, cond, cells)
    start, stop = episodes(ff.g, frames.drive_id)
    assert len(ep) == len(start) and list(ep.row) == list(start)
    drive = frames.drive_id.to_numpy()
    for e, a, b in zip(ep.itertuples(), start, stop):
        assert e.frames == b - a and e.duration_s == (b - a) / 4
        assert e.worst_steer_err_deg == ff.steer_err_deg[a:b].max()
        assert e.key == episode_key(drive[a], frames.frame.iat[a])
        window = [i for i in range(a - 8, a) if i >= 0 and drive[i] == drive[a] and ff.alarms[i]]
        assert e.warned == bool(window)
        if window:
            assert e.lead_s == (a - window[0]) / 4
        else:
            assert np.isnan(e.lead_s)
    assert ep.attrs["n_warned"] == ep.warned.sum()
    # the causes as a tuple per episode or as likely_causes' codes: the same column
    table = cause_table(ff, cond, reductions=False, intervals=False)
    coded = likely_causes(table, cond, ff.start)
    per_row = likely_cause(table, cond, ff.start)
    assert coded.per_row() == per_row and len(set(per_row)) > 1
    with_codes = episode_table(ff, cond, cells, coded)
    pd.testing.assert_frame_equal(with_codes, episode_table(ff, cond, cells, per_row))
    assert list(with_codes.cause) == ["" if not c[0] else f"{c[0]} = {c[1]}" for c in per_row]


def _same_rows(part: pd.DataFrame, whole: pd.DataFrame) -> None:
    """``part`` holds ``whole``'s values at its index (categories may differ: a part's own)."""
    assert list(part.columns) == list(whole.columns)
    for c in whole.columns:
        a, b = part[c], whole[c].loc[part.index]
        if isinstance(b.dtype, pd.CategoricalDtype):
            a, b = a.astype(str), b.astype(str)
        pd.testing.assert_series_equal(a, b, check_index_type=False)


def test_an_episode_list_and_chosen_rows_are_the_whole_tables(frames, ff):
    from drivefail_core.causes import EncodedConditions

    cond = EncodedConditions(condition_columns(frames))
    cells = road_cells(frames.lat, frames.lon)
    rates = cause_table(ff, cond, reductions=False, intervals=False)
    whole = episode_table(ff, cond, cells, likely_causes(rates, cond, ff.start))
    listing = episode_list(ff)
    assert list(listing.columns) == list(LIST_COLUMNS) and len(listing) == len(whole) > 20
    _same_rows(listing, whole[list(LIST_COLUMNS)])
    assert listing.attrs["n_warned"] == whole.attrs["n_warned"]
    rng = np.random.default_rng(0)
    for pick in (np.sort(rng.choice(len(whole), 7, replace=False)), np.arange(3),
                 np.array([len(whole) - 1]), np.zeros(0, dtype=np.int64)):
        part = episode_table(ff, cond, cells, likely_causes(rates, cond, ff.start[pick]),
                             episodes=pick)
        assert list(part.index) == list(pick) and list(part.columns) == list(EPISODE_COLUMNS)
        _same_rows(part, whole)
        assert part.attrs["n_warned"] == int(whole["warned"].iloc[pick].sum())


def test_episode_keys_read_back():
    for drive, frame in [("d1", 0), ("a@b", 12), ("<b>x</b> [l](http://evil.invalid)", 7)]:
        assert parse_episode_key(episode_key(drive, frame)) == (drive, frame)
    for bad in ["", "d1", "@3", "d1@", "d1@x", "d1@-2", "d1@3.5"]:
        assert parse_episode_key(bad) is None


def test_notes_merge_and_reopen(tmp_path):
    key = episode_key("sim-0001", 40)
    kw = dict(drive_id="sim-0001", frame=40, threshold=TH)
    barrier = threading.Barrier(8)

    def tag(i):
        barrier.wait()
        update_note(tmp_path, key, add_tags=[f"t{i}"], **kw)
    threads = [threading.Thread(target=tag, args=(i,)) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    notes = read_notes(tmp_path)
    assert sorted(notes[key]["tags"]) == [f"t{i}" for i in range(8)]  # no tag lost
    saved = update_note(tmp_path, key, remove_tags=["t0"], note="<script>x</script>", **kw)
    assert "t0" not in saved["tags"] and saved["threshold"] == [5.0, 2.0]
    again = read_notes(tmp_path)  # a fresh read, as a re-opened run does
    assert again[key]["note"] == "<script>x</script>"
    assert not any(p.name.startswith(".tmp") for p in (tmp_path / "notes").iterdir())
    exported = json.loads(notes_json(again))
    assert exported["schema"] == 1 and exported["notes"][0]["key"] == key
    with pytest.raises(DrivefailError):
        update_note(tmp_path, "other@1", **kw)
    with pytest.raises(DrivefailError):
        update_note(tmp_path, key, add_tags=["x" * 41], **kw)
    update_note(tmp_path, key, remove_tags=again[key]["tags"], note="", **kw)
    assert read_notes(tmp_path) == {}  # an empty note is removed
    (tmp_path / "notes" / "bad.json").write_text("{")
    with pytest.raises(BadDataError, match="bad.json"):
        read_notes(tmp_path)


def test_a_rewrite_of_the_run_keeps_its_notes(tmp_path, monkeypatch):
    """`drivefail evaluate` / `demo --force` swap the whole run folder: the analysts' notes come
    along (a note written while the new run is being written lands in it too); embeddings, made
    from the old frames, do not."""
    from drivefail_core import open_run
    from drivefail_core.testing import write_synthetic_run

    path = write_synthetic_run(tmp_path, "r", n_frames=120, n_drives=2).path
    key = episode_key("sim-0001", 40)
    update_note(path, key, drive_id="sim-0001", frame=40, threshold=TH, add_tags=["kerb"],
                note="parked van")
    (path / "embeddings.npy").write_bytes(b"old")
    calls = []
    import drivefail_core.runs as runs_mod
    real = runs_mod.write_frame_parts

    def write_parts_and_tag(folder, frames, shard=0):  # a second session tags meanwhile
        calls.append(update_note(path, key, drive_id="sim-0001", frame=40, threshold=TH,
                                 add_tags=["during"]))
        return real(folder, frames, shard)
    monkeypatch.setattr(runs_mod, "write_frame_parts", write_parts_and_tag)
    write_synthetic_run(tmp_path, "r", n_frames=120, n_drives=2)
    assert calls
    notes = read_notes(open_run("r", data_root=tmp_path).path)
    assert sorted(notes[key]["tags"]) == ["during", "kerb"] and notes[key]["note"] == "parked van"
    assert not (path / "embeddings.npy").exists()


def test_combinations_match_unique_over_columns():
    from drivefail_core.triage import _combinations

    rng = np.random.default_rng(5)
    codes = [rng.integers(-1, n, 500) for n in (3, 1, 7, 2)]
    want, want_inv = np.unique(np.stack(codes), axis=1, return_inverse=True)
    got, got_inv = _combinations(codes, [3, 1, 7, 2])
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got_inv, want_inv.reshape(-1))


def test_stored_road_cells_are_kept_for_the_same_frames_only(frames, tmp_path):
    from drivefail_core.hotspots import CELLS_FILE, stored_road_cells

    fresh = road_cells(frames.lat, frames.lon)
    first = stored_road_cells(tmp_path, frames.lat, frames.lon, "a")
    assert (tmp_path / CELLS_FILE).exists()
    again = stored_road_cells(tmp_path, frames.lat, frames.lon, "a")
    for c in (first, again):
        np.testing.assert_array_equal(c.codes, fresh.codes)
        assert c.ids == fresh.ids and c.kind == fresh.kind and c.origin == fresh.origin
        np.testing.assert_array_equal(c.lat, fresh.lat)
    # other frames (a stamp or a count that differs): made again, never the kept ones
    half = stored_road_cells(tmp_path, frames.lat[:100], frames.lon[:100], "a")
    np.testing.assert_array_equal(half.codes, road_cells(frames.lat[:100], frames.lon[:100]).codes)
    moved = frames.lat + 0.01
    np.testing.assert_array_equal(stored_road_cells(tmp_path, moved, frames.lon, "b").codes,
                                  road_cells(moved, frames.lon).codes)
    grid = stored_road_cells(tmp_path, frames.lat, frames.lon, "b", use_h3=False)
    assert grid.kind == "grid" and grid.origin == road_cells(frames.lat, frames.lon,
                                                            use_h3=False).origin
    (tmp_path / CELLS_FILE).write_bytes(b"not a zip")  # damaged: made again
    np.testing.assert_array_equal(stored_road_cells(tmp_path, frames.lat, frames.lon, "a").codes,
                                  fresh.codes)


def test_counts_per_value_from_the_shared_code_equal_one_bincount_per_attribute(frames, monkeypatch):
    from drivefail_core import causes
    from drivefail_core.causes import EncodedConditions

    cond = condition_columns(frames)
    rng = np.random.default_rng(0)
    for limit in (causes.JOINT_CODES, 16):  # every attribute shares the code; some count apart
        monkeypatch.setattr(causes, "JOINT_CODES", limit)
        enc = EncodedConditions(cond)
        assert enc._joint and (set(enc._joint) == set(enc.attributes)) == (limit > 16)
        for rows in (np.arange(0), np.sort(rng.choice(len(frames), 700, replace=False)),
                     np.arange(len(frames))):
            weights = rng.random(len(rows))
            got, got_w = enc.counts(rows), enc.counts(rows, weights=weights)
            for attr in enc.attributes:
                m = len(enc.values[attr])
                np.testing.assert_array_equal(got[attr],
                                              np.bincount(enc.codes[attr][rows], minlength=m))
                np.testing.assert_allclose(got_w[attr], np.bincount(
                    enc.codes[attr][rows], weights=weights, minlength=m), rtol=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 40), max_size=300), st.integers(0, 2000))
def test_unique_codes_answers_as_numpy(keys, extra):
    """The table-based unique of the likely causes and the episodes' conditions gives what
    ``np.unique(…, return_index=True, return_inverse=True)`` gives, on the table path and on
    the sort path (a ``size`` much larger than the keys)."""
    key = np.asarray(keys, dtype=np.int64)
    want = np.unique(key, return_index=True, return_inverse=True)
    for size in (41, 41 + extra * 1000):
        got = unique_codes(key, size)
        for w, g in zip(want, got):
            assert np.array_equal(w, g.reshape(w.shape)), (size, w, g)


def test_failure_frames_take_the_heads_alarms_as_given(frames, ff):
    """Alarms handed in (as a tuple, or a function called when they are needed) give the same
    failures, alarms and leads as alarms computed; at another budget too."""
    col = ff.column
    for b in (0.25, 0.1):
        cut = budget_threshold(frames[col].to_numpy(), b)
        flags = frames[col].to_numpy() >= cut
        given = (cut, flags, np.flatnonzero(flags))
        want = FailureFrames(frames, TH, col, b)
        for alarms in (given, lambda: given):
            got = FailureFrames(frames, TH, col, b, alarms=alarms)
            assert got.alarm_threshold == want.alarm_threshold
            assert np.array_equal(got.alarms, want.alarms)
            assert np.array_equal(got.alarm_rows, want.alarm_rows)
            assert np.array_equal(got.lead, want.lead, equal_nan=True)
        moved = ff.at_budget(b, given)
        assert np.array_equal(moved.alarms, want.alarms) and np.array_equal(moved.lead, want.lead)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.sampled_from(["b", "a", "c", "d", None]), max_size=40),
       st.permutations(["d", "c", "b", "a", "e"]), st.booleans())
def test_category_codes_are_a_sorted_factorize(values, categories, in_order):
    from drivefail_core.causes import category_codes

    if in_order:
        values = sorted((v for v in values if v is not None))
    col = pd.Series(pd.Categorical(values, categories=list(categories)))
    codes, ids = category_codes(col)
    want_codes, want_ids = pd.factorize(pd.Series(values, dtype=object), sort=True)
    assert ids == list(want_ids)
    assert np.array_equal(np.asarray(codes, dtype=np.int64), want_codes)
