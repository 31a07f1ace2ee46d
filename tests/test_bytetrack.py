"""Tests of aprebot.perception.camera.bytetrack: ids over motion, gaps, low boxes, crossings, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from aprebot.config import load_config
from aprebot.core.geometry import iou_xyxy
from aprebot.perception.camera.bytetrack import BoxTrack, ByteTracker

RATE_HZ = 15.0
#: ByteTrack's own settings: plain IoU, a velocity noise of 1/160 of the box height per frame, 1 s of buffer
CT = load_config(sets=["camera_tracking.buffer_scale=0.0", "camera_tracking.buffer_s=1.0",
                       f"camera_tracking.velocity_diffusion={RATE_HZ ** 1.5 / 160!r}"]).camera_tracking
BUFFER_FRAMES = 15  # 1 s at 15 Hz


def tracker() -> ByteTracker:
    return ByteTracker(CT, RATE_HZ)


def box(cx: float, cy: float, w: float = 40.0, h: float = 80.0) -> list[float]:
    return [cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]


def step(tr: ByteTracker, boxes, scores=None, classes=None) -> list[BoxTrack]:
    n = len(boxes)
    scores = [0.9] * n if scores is None else scores
    classes = [0] * n if classes is None else classes
    return tr.update(np.array(boxes, dtype=float).reshape(n, 4), np.array(scores, float),
                     np.array(classes, int))


def ids(out: list[BoxTrack]) -> list[int]:
    return [t.id for t in out]


def test_constant_velocity_one_id_and_filtered_box_close():
    tr = tracker()
    rng = np.random.default_rng(0)
    seen = set()
    for k in range(30):
        truth = np.array(box(100 + 4.0 * k, 200 + 1.5 * k))
        out = step(tr, [truth + rng.normal(0, 0.5, 4)])
        assert len(out) == 1
        seen.add(out[0].id)
        assert out[0].det_index == 0 and out[0].hits == k + 1 and out[0].age_frames == k
        if k >= 10:
            assert np.abs(out[0].xyxy - truth).max() < 2.0
    assert seen == {1}
    # the prediction for the next frame leads the box by about its velocity
    (tid, pred), = tr.predicted()
    assert tid == 1
    assert np.abs(pred - np.array(box(100 + 4.0 * 30, 200 + 1.5 * 30))).max() < 2.0


@pytest.mark.parametrize("gap", [1, 3, BUFFER_FRAMES])
def test_id_survives_gap_within_buffer(gap):
    tr = tracker()
    x = lambda k: 100 + 3.0 * k  # noqa: E731
    for k in range(10):
        assert ids(step(tr, [box(x(k), 200)])) == [1]
    for k in range(10, 10 + gap):
        assert step(tr, []) == []
        assert [i for i, _ in tr.predicted()] == [1]  # lost, still kept
    k = 10 + gap
    out = step(tr, [box(x(k), 200)])  # where it has moved meanwhile
    assert ids(out) == [1]
    assert out[0].hits == 11 and out[0].age_frames == k
    assert tr.counts["tracks_started"] == 1 and tr.counts["tracks_removed"] == 0


def test_gap_longer_than_buffer_gives_new_id_never_reused():
    tr = tracker()
    for _ in range(5):
        assert ids(step(tr, [box(100, 200)])) == [1]
    for _ in range(BUFFER_FRAMES + 1):
        step(tr, [])
    assert tr.predicted() == [] and tr.counts["tracks_removed"] == 1
    assert step(tr, [box(100, 200)]) == []  # a new track: unconfirmed on its first frame
    assert ids(step(tr, [box(100, 200)])) == [2]
    tr.reset()
    assert tr.predicted() == [] and tr.counts["tracks_started"] == 0
    assert ids(step(tr, [box(100, 200)])) == [3]  # first frame after reset: at once, fresh id


def test_low_score_box_continues_but_never_starts_a_track():
    tr = tracker()
    for k in range(5):
        step(tr, [box(100 + 2 * k, 200)])
    for k in range(5, 10):
        out = step(tr, [box(100 + 2 * k, 200)], scores=[0.3])
        assert ids(out) == [1] and out[0].score == pytest.approx(0.3)
    # a lost track is not re-found by a low box (stage 2 is for tracked tracks only) ...
    step(tr, [])
    assert step(tr, [box(122, 200)], scores=[0.3]) == []
    # ... but is by a high one
    assert ids(step(tr, [box(124, 200)])) == [1]

    fresh = tracker()
    for _ in range(10):
        assert step(fresh, [box(100, 200)], scores=[0.3]) == []
    assert fresh.counts["tracks_started"] == 0 and fresh.predicted() == []


def test_new_box_needs_new_track_score():
    tr = tracker()
    for _ in range(5):  # high (>= 0.5) but under new_track_score 0.6: never a track
        assert step(tr, [box(100, 200)], scores=[0.55]) == []
    assert tr.counts["tracks_started"] == 0
    assert step(tr, [box(100, 200)], scores=[0.65]) == []  # unconfirmed
    assert ids(step(tr, [box(100, 200)], scores=[0.55])) == [1]  # confirmed by a high box


def test_spurious_box_is_removed_unconfirmed():
    tr = tracker()
    assert ids(step(tr, [box(100, 200)])) == [1]  # first frame: confirmed at once
    assert ids(step(tr, [box(100, 200), box(400, 200)])) == [1]  # spurious one unconfirmed
    assert ids(step(tr, [box(100, 200)])) == [1]
    assert [i for i, _ in tr.predicted()] == [1]
    assert tr.counts["tracks_started"] == 2 and tr.counts["tracks_removed"] == 1
    # the same box seen twice is confirmed on the second frame, with a fresh id
    step(tr, [box(100, 200), box(400, 200)], classes=[0, 7])
    out = step(tr, [box(100, 200), box(401, 200)], classes=[0, 7])
    assert ids(out) == [1, 3] and out[1].class_id == 7 and out[1].det_index == 1


def test_crossing_boxes_keep_ids():
    tr = tracker()
    rng = np.random.default_rng(1)
    first = None
    for k in range(40):
        a = np.array(box(100 + 5.0 * k, 200))  # moving right
        b = np.array(box(300 - 5.0 * k, 212))  # moving left, overlapping a at k ~ 20
        out = step(tr, [a + rng.normal(0, 0.5, 4), b + rng.normal(0, 0.5, 4)])
        assert len(out) == 2
        by_det = {t.det_index: t.id for t in out}
        if first is None:
            first = by_det
        assert by_det == first, f"frame {k}: ids swapped"
    assert iou_xyxy(np.array([box(200, 200)]), np.array([box(200, 212)]))[0, 0] > 0.7


def test_class_is_the_highest_summed_score():
    tr = tracker()
    for _ in range(4):
        out = step(tr, [box(100, 200)], scores=[0.9], classes=[2])
    for _ in range(3):
        out = step(tr, [box(100, 200)], scores=[0.9], classes=[5])
    assert out[0].class_id == 2
    for _ in range(2):
        out = step(tr, [box(100, 200)], scores=[0.9], classes=[5])
    assert out[0].class_id == 5


def test_bad_input_is_counted_not_raised():
    tr = tracker()
    assert tr.update(np.empty((0, 4)), np.empty(0), np.empty(0, int)) == []
    assert tr.update([], [], []) == []
    rows = [box(100, 200), [np.nan, 1, 2, 3], [50, 50, 40, 60], [10, 10, 12, 30],
            [10, 10, 30, np.inf], [10, 10, 10, 30], box(300, 200)]
    scores = [0.9, 0.9, 0.9, 0.9, 0.9, 0.9, np.nan]
    out = tr.update(np.array(rows), np.array(scores), np.zeros(len(rows), int))
    # frame 3: tracks are unconfirmed (the first frame was empty), nothing reported yet
    assert out == []
    assert tr.counts["boxes_bad"] == 5 and tr.counts["boxes_small"] == 1
    out = tr.update(np.array(rows), np.array(scores), np.zeros(len(rows), int))
    assert len(out) == 1 and out[0].det_index == 0
    assert tr.counts["frames"] == 4 and tr.counts["boxes_bad"] == 10
    assert tr.counts["tracks_started"] == 1


def test_mismatched_arrays_raise():
    tr = tracker()
    with pytest.raises(ValueError, match="lengths differ"):
        tr.update(np.zeros((2, 4)), np.zeros(3), np.zeros(2, int))
    with pytest.raises(ValueError, match=r"\(n, 4\)"):
        tr.update(np.zeros((2, 3)), np.zeros(2), np.zeros(2, int))


def test_settings_from_the_config(cfg):
    ct = cfg.camera_tracking
    assert cfg.camera.rate_hz == 15 and ct.buffer_s == 1.0
    tr = ByteTracker(ct, cfg.camera.rate_hz)
    assert tr.buffer_frames == 15
    assert tr.velocity_noise == pytest.approx(ct.velocity_diffusion * 15 ** -1.5)
    assert ByteTracker(cfg.with_sets(["camera_tracking.buffer_s=0.01"]).camera_tracking, 15.0).buffer_frames == 1
    assert ByteTracker(CT, RATE_HZ).velocity_noise == pytest.approx(1 / 160)


def test_durations_keep_their_meaning_in_seconds_at_30_hz(cfg):
    from aprebot.perception.fusion import Fusion

    slow, fast = cfg, load_config(sets=["camera.rate_hz=30"])
    b15, b30 = (ByteTracker(c.camera_tracking, c.camera.rate_hz) for c in (slow, fast))
    assert (b15.buffer_frames, b30.buffer_frames) == (15, 30)  # 1 s
    # the box velocity's random walk: the same spread after 1 s of frames
    assert b15.velocity_noise * 15 ** 0.5 * 15 == pytest.approx(b30.velocity_noise * 30 ** 0.5 * 30)
    f15, f30 = (Fusion(c.fusion, c.camera.rate_hz) for c in (slow, fast))
    assert (f15.confirm_frames, f30.confirm_frames) == (2, 4)
    assert (f15.camera_only_min_frames, f30.camera_only_min_frames) == (3, 6)
