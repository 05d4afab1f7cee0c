"""compute_features / as_columns on small synthetic scenes, checked against per-window library references."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.stats
from sklearn.metrics import mutual_info_score

from gfvla_data import infotheory as it
from gfvla_data.config import EngineConfig
from gfvla_data.errors import ConfigError
from gfvla_data.features import InfoFeatures, as_columns, compute_features
from gfvla_data.tracks import Entity, make_tracks

FPS = 30.0
T = 120
HANDS = ["left", "right"]
OBJECTS = ["cup", "plate", "box"]


def literal_config(**overrides) -> EngineConfig:
    """The paper's literal rules (no smoothing, plain floor quantization), which the references below implement."""
    return EngineConfig(**{"smoothing_samples": 1, "deadband_m": 0.0, **overrides})


def scene(seed: int = 0, t_count: int = T, valid: np.ndarray | None = None):
    """Two hands and three objects; the right hand carries the cup from frame 40 to 80."""
    rng = np.random.default_rng(seed)
    ents = [Entity(n, "hand", "hand") for n in HANDS] + [Entity(n, "object", n) for n in OBJECTS]
    pos = np.zeros((t_count, len(ents), 3))
    pos[:] = rng.uniform(0.0, 0.6, size=(1, len(ents), 3))
    pos[:, :2] += np.cumsum(rng.normal(0, 0.004, size=(t_count, 2, 3)), axis=0)  # hands wander
    carry = slice(40, 80)
    path = np.cumsum(rng.normal(0.003, 0.004, size=(40, 3)), axis=0)
    pos[carry, 1] = pos[40, 1] + path
    pos[carry, 2] = pos[carry, 1] + np.array([0.0, 0.02, -0.03])  # cup held by the right hand
    pos[80:, 2] = pos[79, 2]
    pos[:, 2:] += rng.normal(0, 0.0005, size=(t_count, 3, 3))  # sensor noise on objects
    return make_tracks(ents, pos, FPS, valid=valid)


def bounds(t, window, mode, n=T):
    if mode == "centered":
        return max(0, t - window // 2), min(n, t - window // 2 + window)
    return max(0, t - window + 1), t + 1


def naive_entropy(x, lo, hi):
    q = it.quantize(x[lo:hi], 0.01)
    q = q[q != it.MASKED]
    if len(q) == 0:
        return np.nan
    return scipy.stats.entropy(np.unique(q, return_counts=True)[1])


def same(got: float, want: float, tol: float) -> None:
    assert (np.isnan(got) and np.isnan(want)) or abs(got - want) <= tol, (got, want)


@pytest.mark.parametrize("mode", ["centered", "causal"])
def test_features_match_naive_references(mode):
    valid = np.ones((T, 5), dtype=bool)
    valid[50:58, 1] = False  # the right hand is lost for a while
    valid[::9, 3] = False  # the plate flickers
    tracks = scene(valid=valid)
    cfg = literal_config(window_mode=mode)
    f = compute_features(tracks, cfg)
    w = cfg.window_samples(FPS)
    assert f.window == w == 30 and f.axes == ("x", "y", "z") and f.hands == [0, 1] and f.objects == [2, 3, 4]
    assert f.entropy.shape == (T, 5, 3) and f.ho_mi.shape == (T, 2, 3) and f.oo_distance.shape == (T, 3, 3)
    pos = tracks.position
    for t in range(0, T, 5):
        lo, hi = bounds(t, w, mode)
        for e in range(5):
            for a in range(3):
                same(f.entropy[t, e, a], naive_entropy(pos[:, e, a], lo, hi), 1e-9)
        np.testing.assert_allclose(f.entropy_total[t], f.entropy[t].sum(axis=1), atol=1e-12)
        for i, h in enumerate(f.hands):
            for j, o in enumerate(f.objects):
                both = valid[lo:hi, h] & valid[lo:hi, o]
                qh = it.quantize(pos[lo:hi, h], 0.01)[both]
                qo = it.quantize(pos[lo:hi, o], 0.01)[both]
                mi = sum(mutual_info_score(qh[:, a], qo[:, a]) for a in range(3)) if both.any() else np.nan
                same(f.ho_mi[t, i, j], mi, 1e-9)
                d = np.linalg.norm(pos[lo:hi, h] - pos[lo:hi, o], axis=1)[both]
                same(f.ho_distance[t, i, j], d.mean() if both.any() else np.nan, 1e-12)
        for i in range(3):
            for j in range(3):
                a, b = f.objects[i], f.objects[j]
                if i == j:
                    assert f.oo_distance[t, i, j] == 0 and f.oo_distance_entropy[t, i, j] == 0
                    continue
                d = np.linalg.norm(pos[:, a] - pos[:, b], axis=1)
                dw = d[lo:hi][np.isfinite(d[lo:hi])]
                same(f.oo_distance[t, i, j], dw.mean() if len(dw) else np.nan, 1e-12)
                same(f.oo_distance_entropy[t, i, j], naive_entropy(d, lo, hi), 1e-9)
    np.testing.assert_array_equal(f.oo_distance, f.oo_distance.transpose(0, 2, 1))
    np.testing.assert_array_equal(f.oo_entropy_decreasing, f.oo_entropy_decreasing.transpose(0, 2, 1))
    np.testing.assert_array_equal(
        f.ho_mi_decreasing.reshape(T, 6),
        it.is_decreasing(f.ho_mi.reshape(T, 6), cfg.trend_samples, cfg.trend_rule),
    )


def test_carried_object_has_the_highest_mi_while_carried():
    f = compute_features(scene(), literal_config())
    during = f.ho_mi[50:70, 1, :].mean(axis=0)  # right hand vs cup, plate, box
    assert during[0] > 0.5 and during[0] > 5 * max(during[1], during[2])
    assert f.ho_distance[60, 1, 0] < 0.05


def test_masked_windows_are_nan():
    valid = np.ones((T, 5), dtype=bool)
    valid[20:100, 0] = False  # left hand gone far longer than a window
    f = compute_features(scene(valid=valid), literal_config())
    assert (
        np.all(np.isnan(f.entropy[60, 0]))
        and np.all(np.isnan(f.ho_mi[60, 0]))
        and np.isnan(f.ho_distance[60, 0, 0])
    )
    assert not f.ho_mi_decreasing[60, 0].any()
    assert np.all(np.isfinite(f.ho_mi[60, 1])) and np.all(np.isfinite(f.entropy[60, 1]))


def test_planar_mode_ignores_z():
    tracks = scene()
    planar = literal_config(planar=True)
    f = compute_features(tracks, planar)
    assert f.axes == ("x", "y") and f.entropy.shape == (T, 5, 2)
    shaken = dataclasses.replace(tracks, position=tracks.position.copy())
    shaken.position[:, :, 2] += np.random.default_rng(5).normal(0, 0.05, size=(T, 5))
    g = compute_features(shaken, planar)
    for name in ("entropy", "ho_mi", "ho_distance", "oo_distance", "oo_distance_entropy"):
        np.testing.assert_array_equal(getattr(f, name), getattr(g, name), err_msg=name)
    full = compute_features(shaken, literal_config())
    assert not np.allclose(full.ho_distance, g.ho_distance)
    d = np.linalg.norm(tracks.position[:, 1, :2] - tracks.position[:, 2, :2], axis=1)
    np.testing.assert_allclose(f.ho_distance[:, 1, 0], it.windowed_mean(d, 30), atol=1e-12)


def test_causal_is_the_centred_window_shifted():
    tracks = scene()
    cen = compute_features(tracks, literal_config(window_mode="centered"))
    cau = compute_features(tracks, literal_config(window_mode="causal"))
    w = cen.window
    shift = w - 1 - w // 2  # causal(t) covers the same samples as centred(t - shift), away from the ends
    for name in ("entropy", "ho_mi", "ho_distance", "oo_distance_entropy"):
        a, b = getattr(cau, name)[w:], getattr(cen, name)[w - shift : T - shift]
        np.testing.assert_allclose(a, b, atol=1e-12, err_msg=name)
    assert not np.allclose(cau.ho_mi, cen.ho_mi)


def test_smoothing_averages_positions_before_quantization():
    tracks = scene()
    f1 = compute_features(tracks, literal_config())
    f5 = compute_features(tracks, literal_config(smoothing_samples=5))
    # Object sensor noise straddles bin edges; smoothing removes much of that jitter.
    still = slice(90, 120)
    assert f5.entropy[still, 3].sum() <= f1.entropy[still, 3].sum()
    smooth_x = it.windowed_mean(tracks.position[:, 3, 0], 5, "centered")
    np.testing.assert_allclose(f5.entropy[:, 3, 0], it.windowed_entropy(smooth_x, 30, 0.01), atol=1e-12)
    # Masked samples stay masked after smoothing.
    valid = np.ones((T, 5), dtype=bool)
    valid[:, 4] = False
    g = compute_features(scene(valid=valid), literal_config(smoothing_samples=5))
    assert np.all(np.isnan(g.entropy[:, 4]))


def test_plugin_bias_on_independent_noise_vs_miller_madow():
    """Independent hand and object noise (3-4 occupied 1 cm bins per axis): the plug-in MI from a 1 s window
    (30 samples) sits far above the paper's 0.05 threshold on every frame. The Miller-Madow estimator
    (EngineConfig.estimator) lowers it, and a longer window (EngineConfig.window_s) lowers it further."""
    rng = np.random.default_rng(7)
    n = 600
    ents = [Entity("hand", "hand", "hand"), Entity("cup", "object", "cup")]
    pos = 0.3 + rng.normal(0, 0.006, size=(n, 2, 3))  # no coupling at all: the true MI is 0
    tracks = make_tracks(ents, pos, FPS)
    plug = compute_features(tracks, literal_config(estimator="plugin")).ho_mi[:, 0, 0]
    mm = compute_features(tracks, literal_config(estimator="miller_madow")).ho_mi[:, 0, 0]
    long_plug = compute_features(tracks, literal_config(window_s=4.0)).ho_mi[:, 0, 0]
    threshold = literal_config().mi_threshold
    assert np.all(plug > threshold)
    assert plug.mean() > 4 * threshold
    assert mm.mean() < 0.8 * plug.mean()
    assert long_plug.mean() < 0.5 * plug.mean()


def test_as_columns_names_and_types():
    tracks = scene()
    f = compute_features(tracks, literal_config())
    cols = as_columns(f, tracks)
    expected = 5 * 3 + 5 + 3 * 2 * 3 + 3 * 3
    assert len(cols) == expected
    assert all(v.dtype == np.float32 and v.shape == (T,) for v in cols.values())
    assert list(cols)[:4] == ["entropy/left/x", "entropy/left/y", "entropy/left/z", "entropy/right/x"]
    np.testing.assert_allclose(cols["mi/right/cup"], f.ho_mi[:, 1, 0].astype(np.float32))
    np.testing.assert_allclose(cols["distance/left/box"], f.ho_distance[:, 0, 2].astype(np.float32))
    np.testing.assert_array_equal(
        cols["mi_decreasing/right/cup"], f.ho_mi_decreasing[:, 1, 0].astype(np.float32)
    )
    np.testing.assert_allclose(cols["oo_distance/plate/box"], f.oo_distance[:, 1, 2].astype(np.float32))
    np.testing.assert_allclose(
        cols["oo_distance_entropy/cup/box"], f.oo_distance_entropy[:, 0, 2].astype(np.float32)
    )
    assert (
        "oo_distance/box/plate" not in cols
        and "entropy_total/cup" in cols
        and "oo_entropy_decreasing/cup/plate" in cols
    )


def test_scenes_without_hands_or_objects():
    ents = [Entity("cup", "object", "cup")]
    tracks = make_tracks(ents, np.zeros((10, 1, 3)), FPS)
    f = compute_features(tracks, literal_config())
    assert isinstance(f, InfoFeatures)
    assert f.ho_mi.shape == (10, 0, 1) and f.oo_distance.shape == (10, 1, 1) and f.entropy.shape == (10, 1, 3)
    assert np.all(f.entropy == 0)
    hands_only = make_tracks([Entity("l", "hand", "hand")], np.zeros((10, 1, 3)), FPS)
    g = compute_features(hands_only, literal_config())
    assert g.ho_mi.shape == (10, 1, 0) and g.oo_distance_entropy.shape == (10, 0, 0)
    assert len(as_columns(g, hands_only)) == 4


def test_invalid_config_is_refused():
    with pytest.raises(ConfigError):
        compute_features(scene(), literal_config(trend_rule="steepest"))
