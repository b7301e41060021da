"""Why the driving model fails: failure rate, onset recall and the predictor's reduction broken
down by condition, with intervals and lift over the base rate.

Conditions are every ``scene_*`` column of the run (numbers with many values cut at their
quartiles) and attributes derived for any run (:func:`derived_attributes`): speed band, steering
magnitude, GPS curvature, junction proximity (where the run knows the distance to the next
intersection), time of day (where the frames carry a clock) and the drive. Per condition value:

- failure rate of its frames, a Wilson interval, lift = rate / base rate;
- onset recall: the fraction of its fresh onsets with an alarm in the 2 s before;
- reduction: the fraction of its failing frames among the run's alarms (the top b of all frames
  by the hazard head): the run's reduction at b broken down by value;
- both with a bootstrap interval resampling the run's drives, the alarms held fixed (one set of
  resamples; a pass over the value's own frames: :meth:`ClusterResamples.ratio_samples`, the
  fast path of :func:`~drivefail_core.bootstrap.cluster_bootstrap`).

Definitions: ``docs/evaluation.md`` ("Causes").
"""
from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import numpy as np
import pandas as pd

from .bootstrap import N_BOOT, ClusterResamples
from .constants import HORIZON
from .failures import FailureFrames
from .rates import lift, wilson_interval

__all__ = ["derived_attributes", "condition_columns", "category_codes", "cause_table", "top_conditions",
           "cause_sentence", "likely_cause", "likely_causes", "LikelyCauses", "CAUSE_COLUMNS", "MIN_FAILURES"]

SPEED_BANDS_KMH = (0, 10, 30, 50, 70, math.inf)
STEER_BANDS_DEG = (0, 10, 30, 90, math.inf)
CURVATURE_BANDS_1PM = (0, 0.005, 0.02, 0.05, math.inf)   # radius > 200 m, 50–200, 20–50, < 20 m
JUNCTION_BANDS_M = (0, 10, 30, 80, math.inf)
HOUR_BANDS = (0, 6, 10, 16, 20, 24)
MAX_LEVELS = 12          # a category column with more values keeps its most frequent ones
JOINT_CODES = 2**16      # value combinations one shared per-frame code holds (EncodedConditions)
MIN_FAILURES = 10        # the sentence names only conditions with at least this many failing frames
EARTH_M_PER_DEG = 111_320.0


def _category(codes: np.ndarray, names) -> pd.Categorical:
    """Labels as a categorical from value codes into ``names`` (no string per frame); duplicate
    names (two cuts that print alike) are merged."""
    names = [str(v) for v in names]
    if len(set(names)) < len(names):
        return pd.Categorical(np.asarray(names, dtype=object)[codes])
    return pd.Categorical.from_codes(np.asarray(codes, dtype=np.int64), categories=names)


def _bands(values: np.ndarray, edges, unit: str) -> pd.Categorical:
    """Labels "a–b unit" (last "≥ a unit") of ``values`` cut at ``edges``; "" for NaN."""
    labels = [f"≥ {edges[i]:g} {unit}" if math.isinf(edges[i + 1]) else
              f"{edges[i]:g}–{edges[i + 1]:g} {unit}" for i in range(len(edges) - 1)]
    idx = np.clip(np.searchsorted(np.asarray(edges[1:-1], float), values, side="right"),
                  0, len(labels) - 1)
    idx[~np.isfinite(values)] = len(labels)
    return _category(idx, labels + [""])


def gps_curvature(lat, lon, segment) -> np.ndarray:
    """|curvature| of the GPS track (1/m): heading change over distance between the frame's
    neighbours of the same drive (NaN at drive ends, without GPS or when standing)."""
    lat = np.asarray(lat, np.float64)
    lon = np.asarray(lon, np.float64)
    seg = np.asarray(segment)
    n = len(lat)
    out = np.full(n, np.nan)
    if n < 3:
        return out
    k = math.cos(math.radians(float(np.nanmean(lat)) if np.isfinite(lat).any() else 0.0))
    x, y = lon * k * EARTH_M_PER_DEG, lat * EARTH_M_PER_DEG
    dx, dy = np.diff(x), np.diff(y)
    heading = np.arctan2(dy, dx)
    step = np.hypot(dx, dy)
    turn = np.angle(np.exp(1j * (heading[1:] - heading[:-1])))
    dist = 0.5 * (step[1:] + step[:-1])
    same = (seg[2:] == seg[1:-1]) & (seg[1:-1] == seg[:-2])
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = np.where(same & (step[1:] > 0.2) & (step[:-1] > 0.2), np.abs(turn) / dist, np.nan)
    out[1:-1] = kappa
    return out


def derived_attributes(frames: pd.DataFrame) -> pd.DataFrame:
    """Conditions any run has (one column per attribute, text labels, "" where unknown):
    ``speed_band``, ``steer_band``, ``gps_curvature`` (with GPS), ``junction`` (with
    ``scene_dist_to_intersection_m``), ``time_of_day`` (with a ``clock_h`` or ``timestamp``
    column), ``drive``."""
    out = {"speed_band": _bands(frames["speed_kmh"].to_numpy(np.float64), SPEED_BANDS_KMH, "km/h"),
           "steer_band": _bands(np.abs(frames["steer_deg"].to_numpy(np.float64)),
                                STEER_BANDS_DEG, "°")}
    if {"lat", "lon"} <= set(frames.columns) and frames["lat"].notna().any():
        out["gps_curvature"] = _bands(gps_curvature(frames["lat"], frames["lon"],
                                                    pd.factorize(frames["drive_id"])[0]),
                                      CURVATURE_BANDS_1PM, "1/m")
    if "scene_dist_to_intersection_m" in frames.columns:
        out["junction"] = _bands(frames["scene_dist_to_intersection_m"].to_numpy(np.float64),
                                 JUNCTION_BANDS_M, "m to junction")
    hour = None
    if "clock_h" in frames.columns:
        hour = frames["clock_h"].to_numpy(np.float64)
    elif "timestamp" in frames.columns:
        ts = pd.to_datetime(frames["timestamp"], errors="coerce", utc=True)
        hour = (ts.dt.hour + ts.dt.minute / 60).to_numpy(np.float64)
    if hour is not None:
        out["time_of_day"] = _bands(hour, HOUR_BANDS, "h")
    codes, uniques = pd.factorize(frames["drive_id"])
    out["drive"] = _category(codes, uniques)
    return pd.DataFrame(out, index=frames.index)


def _labels(col: pd.Series) -> pd.Categorical:
    """A scene column as text labels: bools and few-valued columns as they are, other numbers
    cut at their quartiles ("q1 a–b" …), the rarest categories beyond MAX_LEVELS as "other"
    (a categorical: the labels are made per value, not per frame)."""
    s = col
    if s.dtype == bool or s.dtype.name == "boolean":
        return _category(s.fillna(False).to_numpy(bool).astype(np.int64), ["no", "yes"])
    if pd.api.types.is_numeric_dtype(s) and s.nunique(dropna=True) > MAX_LEVELS:
        v = s.to_numpy(np.float64)
        qs = np.unique(np.nanquantile(v, [0.25, 0.5, 0.75]))
        edges = np.concatenate(([-math.inf], qs, [math.inf]))
        idx = np.clip(np.searchsorted(qs, v, side="right"), 0, len(qs))
        names = []
        for i in range(len(edges) - 1):
            lo, hi = edges[i], edges[i + 1]
            names.append(f"< {hi:.3g}" if math.isinf(lo) else f"≥ {lo:.3g}" if math.isinf(hi)
                         else f"{lo:.3g}–{hi:.3g}")
        idx[~np.isfinite(v)] = len(names)
        return _category(idx, names + [""])
    codes, uniques = pd.factorize(s)          # missing values: code −1, shown as ""
    names = [str(u) for u in uniques] + [""]
    codes = np.where(codes < 0, len(names) - 1, codes)
    counts = np.bincount(codes, minlength=len(names))
    present = [i for i in np.argsort(-counts, kind="stable") if counts[i]]
    if len(present) > MAX_LEVELS:             # the most frequent keep their name
        rare = np.zeros(len(names), dtype=bool)
        rare[present[MAX_LEVELS - 1:]] = True
        names.append("other")
        codes = np.where(rare[codes], len(names) - 1, codes)
    return _category(codes, names)


def condition_columns(frames: pd.DataFrame) -> pd.DataFrame:
    """Every condition of the run as text labels: the ``scene_*`` columns (ground truth, where
    known), then :func:`derived_attributes`."""
    scene = {c: _labels(frames[c]) for c in frames.columns if c.startswith("scene_")}
    return pd.concat([pd.DataFrame(scene, index=frames.index), derived_attributes(frames)], axis=1)


CAUSE_COLUMNS = (
    "attribute", "value", "ground_truth", "frames", "share", "failing_frames", "failure_rate",
    "rate_lo", "rate_hi", "lift", "onsets", "warned", "onset_recall", "recall_lo", "recall_hi",
    "reduction", "reduction_lo", "reduction_hi")


def category_codes(col: pd.Series) -> tuple[np.ndarray, list[str]]:
    """A categorical column's values present, in text order, and each row's code into them
    (``pd.factorize(..., sort=True)`` of its text, without a string per row). A missing value
    has code −1. The codes are in the smallest of int16, int32, int64 that holds them, or the
    column's own codes as they are when those are already the answer (at 10M frames ~20
    against ~220 ms: no copy, no count)."""
    cats = np.asarray([str(c) for c in col.cat.categories], dtype=object)
    raw = col.cat.codes.to_numpy()
    # every code present opens a run of equal codes: read at the runs' starts, not counted
    starts = np.flatnonzero(raw[1:] != raw[:-1]) + 1
    present = np.unique(np.concatenate((raw[:1], raw[starts])))
    used = present[present >= 0].astype(np.int64)
    used = used[np.argsort(cats[used], kind="stable")]
    if np.array_equal(used, np.arange(len(cats))):  # all present, already in text order
        return raw, list(cats)
    recode = np.full(len(cats) + 1, -1, dtype=np.result_type(np.int16, np.min_scalar_type(len(used))))
    recode[used] = np.arange(len(used))
    return recode[raw], list(cats[used])


class EncodedConditions:
    """:func:`condition_columns` as codes, once per run: per attribute its values (text), each
    frame's value code, and the frames grouped by value (what every threshold reuses); one code
    per frame shared by the attributes with few values (:meth:`counts` of all in one pass)."""

    def __init__(self, conditions: pd.DataFrame):
        self.n = len(conditions)
        self.attributes = list(conditions.columns)
        self.values, self.codes, self.members = {}, {}, {}
        for attr in self.attributes:
            col = conditions[attr]
            if not isinstance(col.dtype, pd.CategoricalDtype):
                col = col.astype(str).astype("category")
            codes, values = category_codes(col)
            self.values[attr] = np.asarray(values, dtype=object)
            # the smallest integers that hold them (a 10M-frame run: 10–20 MB an attribute, not
            # 80), and a radix sort groups the frames by value
            codes = codes.astype(np.min_scalar_type(-max(len(values), 1)))
            self.codes[attr] = codes
            order = np.argsort(codes, kind="stable")
            bounds = np.concatenate(([0], np.cumsum(np.bincount(codes, minlength=len(values)))))
            self.members[attr] = (order.astype(np.int32) if self.n < 2**31 else order, bounds)
        # the attributes with few values share one code per frame (their value codes' mixed
        # radix, < 2^16 combinations): one gather and bincount over a threshold's failing frames
        # counts them all (a 10M-frame run at 25 % failing: 41 → 12 ms for six attributes)
        self._joint, self._joint_shape, size = [], [], 1
        for attr in self.attributes:
            m = len(self.values[attr])
            if m and size * m <= JOINT_CODES:
                self._joint.append(attr)
                self._joint_shape.append(m)
                size *= m
        joint = np.zeros(self.n, dtype=np.uint16)
        stride = 1
        for attr, m in zip(self._joint, self._joint_shape):
            joint += self.codes[attr].astype(np.uint16) * np.uint16(stride)
            stride *= m
        self.joint_code = joint

    def counts(self, rows: np.ndarray, weights: np.ndarray | None = None) -> dict:
        """{attribute: frames ``rows`` per value} (``weights``: their sum per value instead)."""
        out = {}
        if self._joint:
            size = int(np.prod(self._joint_shape))
            t = np.bincount(self.joint_code[rows], weights=weights, minlength=size
                            ).reshape(self._joint_shape[::-1])  # the last attribute varies slowest
            for i, attr in enumerate(self._joint):
                axis = len(self._joint) - 1 - i
                out[attr] = t.sum(axis=tuple(a for a in range(t.ndim) if a != axis))
        for attr in self.attributes:
            if attr not in out:
                out[attr] = np.bincount(self.codes[attr][rows], weights=weights,
                                        minlength=len(self.values[attr]))
        return out

    def rows(self, attr: str, j: int) -> np.ndarray:
        order, bounds = self.members[attr]
        return order[bounds[j]:bounds[j + 1]]


def _pick(spec, table: pd.DataFrame) -> np.ndarray:
    """Rows of ``table`` a ``reductions`` / ``intervals`` spec asks for: True all, False none,
    a number k the first k, attribute names (a list) their rows, or a tuple of those (union)."""
    if isinstance(spec, tuple):
        out = np.zeros(len(table), dtype=bool)
        for part in spec:
            out |= _pick(part, table)
        return out
    if spec is True:
        return np.ones(len(table), dtype=bool)
    if spec is False or spec is None:
        return np.zeros(len(table), dtype=bool)
    if isinstance(spec, (int, np.integer)):
        return np.arange(len(table)) < int(spec)
    return table["attribute"].isin(list(spec)).to_numpy()


def _resamples(enc: EncodedConditions, seg_code: np.ndarray, n_boot: int) -> ClusterResamples:
    """Drive resamples of the run's frames, kept on ``enc`` (the run's) for these drive codes:
    they depend on neither the threshold nor the budget."""
    cache = enc.__dict__.setdefault("_resamples", {})
    hit = cache.get(n_boot)
    if hit is None or hit[0] is not seg_code:
        hit = cache[n_boot] = (seg_code, ClusterResamples(seg_code, n_boot))
    return hit[1]


def _threshold_table(ff: FailureFrames, enc: EncodedConditions) -> pd.DataFrame:
    """The cause table's columns that depend on the threshold only (frames, failing frames,
    rates, lift, onsets), in its order: once per threshold, kept in ``ff.per_threshold``."""
    kept = ff.per_threshold.get("causes")
    if kept is not None and kept[0] is enc:
        return kept[1]
    g = ff.g
    onset_rows = ff.onset_rows
    failing_rows = ff.failing_rows
    base = float(g.mean()) if ff.n else math.nan
    parts = []
    failing, onsets = enc.counts(failing_rows), enc.counts(onset_rows)  # passes over those only
    for attr in enc.attributes:
        values = enc.values[attr]
        m = len(values)
        n_v = np.diff(enc.members[attr][1])                    # frames per value, once per run
        k_v = failing[attr]
        parts.append(pd.DataFrame({
            "attribute": attr, "value": values, "ground_truth": attr.startswith("scene_"),
            "frames": n_v, "share": n_v / max(ff.n, 1), "failing_frames": k_v,
            "failure_rate": k_v / np.maximum(n_v, 1),
            "onsets": onsets[attr], "_j": np.arange(m)}))
    t = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(
        columns=["attribute", "value", "frames", "failing_frames", "failure_rate", "onsets", "_j"])
    t = t[t["value"] != ""]
    lo, hi = wilson_interval(t["failing_frames"].to_numpy(), t["frames"].to_numpy())
    t["rate_lo"], t["rate_hi"] = lo, hi
    t["lift"] = lift(t["failure_rate"].to_numpy(), base)
    t = t.sort_values(["lift", "failing_frames"], ascending=[False, False],
                      kind="stable").reset_index(drop=True)
    t.attrs["base_rate"] = base
    ff.per_threshold["causes"] = (enc, t)
    return t


def cause_table(ff: FailureFrames, conditions, *, reductions=True, intervals=True,
                n_boot: int = N_BOOT, lead_frames: int = HORIZON) -> pd.DataFrame:
    """One row per (attribute, value) (columns :data:`CAUSE_COLUMNS`), highest lift first.

    ``conditions``: :func:`condition_columns`' table, or its :class:`EncodedConditions`.
    ``reduction``: the share of the value's failing frames among the run's alarms (``ff.alarms``,
    the top ``ff.budget`` of all frames by the hazard head, which every page shows): the run's
    reduction broken down by value, as ``onset_recall`` breaks down its onset recall (NaN
    without a hazard head or a failing frame). Which rows get a reduction and which bootstrap
    intervals: ``reductions`` and ``intervals``, each True (all), False (none), a number k (the
    first k), attribute names, or a tuple of these (a row with an interval has its value too);
    the other rows are NaN there. Intervals
    resample the run's drives with the alarms held fixed (one set of resamples for all rows).
    ``attrs["base_rate"]``: the failure rate of all frames."""
    enc = conditions if isinstance(conditions, EncodedConditions) else EncodedConditions(conditions)
    g = ff.g
    t = _threshold_table(ff, enc).copy()
    base = t.attrs["base_rate"]
    attr_of, j_of = t["attribute"].to_numpy(), t["_j"].to_numpy()
    by_attr = t.groupby("attribute", sort=False).indices

    def per_row(counts: dict) -> np.ndarray:  # {attribute: per value} → per table row
        out = np.zeros(len(t), dtype=np.float64)
        for attr, rows in by_attr.items():
            out[rows] = counts[attr][j_of[rows]]
        return out

    # the budget's part: warned onsets and alarmed failing frames per value (passes over those)
    onset_rows = ff.onset_rows
    warned = ff.warned(lead_frames)
    w = per_row(enc.counts(onset_rows, weights=warned)).astype(np.int64)
    on = t["onsets"].to_numpy()
    t["warned"] = w
    t["onset_recall"] = np.where((on > 0) & (ff.score is not None), w / np.maximum(on, 1), np.nan)
    for c in ("reduction", "recall_lo", "recall_hi", "reduction_lo", "reduction_hi"):
        t[c] = math.nan
    want_iv = _pick(intervals, t)
    k = t["failing_frames"].to_numpy()
    want_red = (_pick(reductions, t) | want_iv) & (k > 0)  # an interval's row has its value
    if ff.score is not None and (want_red.any() or want_iv.any()):
        failing_rows = ff.failing_rows
        caught_rows = failing_rows[ff.alarms[failing_rows]]
        caught_v = per_row(enc.counts(caught_rows))
        t.loc[want_red, "reduction"] = caught_v[want_red] / k[want_red]
        if want_iv.any():
            _fill_intervals(t, ff, enc, want_iv, want_red, n_boot, {
                "onsets": onset_rows, "warned": onset_rows[warned],
                "failing": failing_rows, "caught": caught_rows})
    t = t[list(CAUSE_COLUMNS)]
    t.attrs.update(base_rate=base, n_frames=ff.n, n_failing=int(g.sum()), budget=ff.budget,
                   column=ff.column)
    return t


FEW_VALUES = 64  # an attribute with at most this many values counts per (value, drive) directly


def _fill_intervals(t: pd.DataFrame, ff: FailureFrames, enc: EncodedConditions,
                    want_iv: np.ndarray, want_red: np.ndarray, n_boot: int, sets: dict) -> None:
    """The bootstrap intervals of the rows ``want_iv`` (onset recall, and reduction where
    ``want_red``), in place: per value and drive the counts of the ``sets`` (rows of onsets,
    warned onsets, failing and alarmed failing frames), one bincount over each set's rows per
    attribute, the attributes two at a time; then one matrix product with the drive resamples
    per ratio."""
    boot = _resamples(enc, ff.seg.code, n_boot)
    n_drives = boot.n_clusters
    attr_of, j_of = t["attribute"].to_numpy(), t["_j"].to_numpy()
    drive_of = {name: boot.codes[rows] for name, rows in sets.items()}
    kept = ff.per_threshold.setdefault("cause_counts", {})  # onsets, failing: its budgets'
    attrs = list(dict.fromkeys(attr_of[want_iv]))

    def counted(attr: str) -> dict:  # {set: (drives, the attribute's asked values)}
        js = j_of[want_iv & (attr_of == attr)]
        m = len(enc.values[attr])
        out = {}
        for name, rows in sets.items():
            key_kept = (name, attr, js.tobytes())
            counts = kept.get(key_kept) if name in ("onsets", "failing") else None
            if counts is None:
                if m <= FEW_VALUES:  # a bin per (value, drive): no lookup of the asked values
                    key = enc.codes[attr][rows].astype(np.int64)
                    key *= n_drives
                    key += drive_of[name]
                    counts = np.bincount(key, minlength=m * n_drives).reshape(m, n_drives)[js].T
                else:  # many values (the drives themselves): a column per asked value only
                    column = np.full(m, len(js), dtype=np.int64)
                    column[js] = np.arange(len(js))
                    key = column[enc.codes[attr][rows]]
                    key *= n_drives
                    key += drive_of[name]
                    counts = np.bincount(key, minlength=(len(js) + 1) * n_drives
                                         ).reshape(len(js) + 1, n_drives)[:len(js)].T
                if name in ("onsets", "failing"):
                    kept[key_kept] = counts
            out[name] = counts
        return out

    # numpy's gathers and bincounts let go of the GIL for much of their time: two cores help
    with ThreadPoolExecutor(2) as pool:
        counts = dict(zip(attrs, pool.map(counted, attrs)))
    on = t["onsets"].to_numpy()
    columns = {c: t[c].to_numpy(dtype=np.float64, copy=True)
               for c in ("recall_lo", "recall_hi", "reduction_lo", "reduction_hi")}
    for attr in attrs:
        rows = np.flatnonzero(want_iv & (attr_of == attr))
        for name, est, ok, num, den in (("recall", t["onset_recall"].to_numpy(), on > 0,
                                         "warned", "onsets"),
                                        ("reduction", t["reduction"].to_numpy(), want_red,
                                         "caught", "failing")):
            fill = ok[rows]
            if fill.any():
                lo, hi = boot.interval(boot.sum_ratio_samples(counts[attr][num],
                                                              counts[attr][den]), est[rows])
                columns[f"{name}_lo"][rows[fill]] = np.asarray(lo)[fill]
                columns[f"{name}_hi"][rows[fill]] = np.asarray(hi)[fill]
    for c, v in columns.items():
        t[c] = v


def top_conditions(table: pd.DataFrame, k: int = 3, min_failures: int = MIN_FAILURES,
                   skip=("drive",)) -> pd.DataFrame:
    """The conditions that raise the failure rate surely: the Wilson interval's lower bound
    above the base rate, at least ``min_failures`` failing frames, not all frames; highest lift
    first, one value per attribute; ``skip`` attributes left out (a drive is not a cause)."""
    base = table.attrs.get("base_rate", math.nan)
    t = table[(table["rate_lo"] > base) & (table["failing_frames"] >= min_failures)
              & (table["share"] < 1.0) & ~table["attribute"].isin(list(skip))]
    return t.drop_duplicates("attribute").head(k)


def cause_sentence(table: pd.DataFrame, k: int = 3) -> str:
    """One sentence naming the top conditions with their rates, intervals and lift (plain
    text: the caller escapes it for Markdown or HTML)."""
    base = table.attrs.get("base_rate", math.nan)
    top = top_conditions(table, k)
    if top.empty:
        return (f"No condition raises the failure rate clearly above the base rate of "
                f"{base:.1%} (none has its interval's lower bound above it with "
                f"{MIN_FAILURES}+ failing frames).")
    parts = [f"{r.attribute} = {r.value} ({r.failure_rate:.1%} [{r.rate_lo:.1%}, {r.rate_hi:.1%}], "
             f"{r.lift:.1f}× the base rate)" for r in top.itertuples()]
    return (f"Failures are most likely with {', '.join(parts[:-1]) + ' and ' if len(parts) > 1 else ''}"
            f"{parts[-1]}; the base rate is {base:.1%} of {table.attrs.get('n_frames', 0):,} frames.")


class LikelyCauses(NamedTuple):
    """:func:`likely_causes`: the distinct answers, and each row's index into them."""
    distinct: list
    codes: np.ndarray

    def per_row(self) -> list[tuple[str, str, float]]:
        return [self.distinct[i] for i in self.codes]


def likely_cause(table: pd.DataFrame, conditions, rows) -> list[tuple[str, str, float]]:
    """Per row of ``rows``: the ground-truth condition (a ``scene_*`` value) with the highest
    lift above 1 among the frame's own values — ``(attribute, value, lift)`` — or ("", "", nan)
    where the run has no ground truth or none of the frame's values fails more than the base
    rate. The hazard actually present (``scene_hazard`` other than "none") is named first when
    it fails above the base rate. ``conditions``: :func:`condition_columns`' table or its
    :class:`EncodedConditions`."""
    return likely_causes(table, conditions, rows).per_row()


def unique_codes(key: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``np.unique(key, return_index=True, return_inverse=True)`` of integer codes in
    [0, ``size``), by a table of ``size`` entries instead of a sort (a million episodes: ~15
    against ~180 ms here); a sort when ``size`` would outgrow the keys."""
    key = np.asarray(key, dtype=np.int64)
    if size > max(4 * len(key), 1 << 16):
        return np.unique(key, return_index=True, return_inverse=True)
    seen = np.zeros(size, dtype=bool)
    seen[key] = True
    uniq = np.flatnonzero(seen)
    code = np.zeros(size, dtype=np.int64)
    code[uniq] = np.arange(len(uniq))
    inverse = code[key]
    first = np.full(len(uniq), len(key), dtype=np.int64)
    np.minimum.at(first, inverse, np.arange(len(key)))
    return uniq, first, inverse


def likely_causes(table: pd.DataFrame, conditions, rows) -> LikelyCauses:
    """:func:`likely_cause` as its few distinct answers and a code per row (no tuple per row:
    a 10M-frame run has about a million failure episodes)."""
    enc = conditions if isinstance(conditions, EncodedConditions) else EncodedConditions(conditions)
    rows = np.atleast_1d(np.asarray(rows, dtype=np.int64))
    gt = table[table["ground_truth"]]
    attrs = [c for c in enc.attributes if c.startswith("scene_") and c in set(gt["attribute"])]
    if not attrs or not len(rows):
        return LikelyCauses([("", "", math.nan)], np.zeros(len(rows), dtype=np.int64))
    codes = np.empty((len(attrs), len(rows)), dtype=np.int64)
    lifts = np.full((len(attrs), len(rows)), -np.inf)
    for i, a in enumerate(attrs):
        sub = gt[gt["attribute"] == a]
        lookup = dict(zip(sub["value"], sub["lift"]))
        values = enc.values[a]
        lv_of = np.array([lookup.get(v, np.nan) for v in values], dtype=np.float64)
        c = enc.codes[a][rows]
        codes[i] = c
        lv = lv_of[c]
        lifts[i] = np.where(np.isfinite(lv) & (lv > 1.0), lv, -np.inf)  # above the base rate
        if a == "scene_hazard":  # a hazard present (that fails above the base rate) comes first
            present = ~np.isin(values, ["none", "", "nan"])[c]
            lifts[i] = np.where(present & np.isfinite(lifts[i]), np.inf, lifts[i])
    best = np.argmax(lifts, axis=0)
    # the answer depends only on (best attribute, its value code): made once per such pair
    width = 1 + int(codes.max(initial=0))
    pair = best * width + codes[best, np.arange(len(rows))]
    uniq, first, inverse = unique_codes(pair, len(attrs) * width)
    answers = []
    for j in first:
        b = best[j]
        lv = lifts[b, j]
        if lv == -np.inf:
            answers.append(("", "", math.nan))
            continue
        a = attrs[b]
        v = str(enc.values[a][codes[b, j]])
        if lv == np.inf:
            sub = gt[(gt["attribute"] == a) & (gt["value"] == v)]["lift"]
            lv = float(sub.iloc[0]) if len(sub) else math.nan
        answers.append((a, v, float(lv)))
    return LikelyCauses(answers, inverse.reshape(-1).astype(np.int64, copy=False))
