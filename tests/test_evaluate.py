"""core.evaluate metrics on hand-made results with known answers, and the
CLI (orient track) on a small written take."""

from __future__ import annotations

import numpy as np
import pytest

from core.evaluate import CLIPS, TARGET_PCT, summarise, target_check, track_metrics
from core.take import Truth
from core.trackers.base import TrackResult


def _truth(n=101, contacts=None):
    t = np.arange(n) / 10.0
    pos = np.stack([t, np.zeros(n), np.ones(n)], 1)           # 1 m/s along x: 10 m
    return Truth(times=t, pelvis_pos=pos, pelvis_vel=np.tile([1.0, 0, 0], (n, 1)),
                 seg_quat=np.zeros((n, 15, 4)), contacts=contacts)


def test_distance_errors_known():
    tr = _truth()
    n = len(tr.times)
    est = tr.pelvis_pos.copy()
    est[:, 1] = 0.003 * np.arange(n)                           # lateral error growing to 0.3 m
    est[:, 2] += 0.04
    res = TrackResult(est, None, np.full(n, -1), {})
    m = track_metrics(res, tr, np.zeros((n, 2, 3)))
    assert m["dist"] == pytest.approx(10.0)
    assert m["final_h"] == pytest.approx(0.3)
    assert m["pct"] == pytest.approx(3.0)
    assert m["rms_h"] == pytest.approx(np.sqrt(np.mean((0.003 * np.arange(n)) ** 2)))
    assert m["final_v"] == pytest.approx(0.04)
    assert not m["diverged"]
    res2 = TrackResult(est + [20.0, 0, 0], None, np.full(n, -1), {})
    assert track_metrics(res2, tr, np.zeros((n, 2, 3)))["diverged"]


def test_contacts_flight_and_skate_known():
    n = 101
    c = np.zeros((n, 2), bool)
    c[:50, 0] = True          # point 0 planted for 50 frames
    c[60:, 1] = True          # flight on frames 50..59, then point 1 planted
    tr = _truth(n, c)
    posture = np.zeros((n, 2, 3))
    # posture such that point 0's world position (truth pelvis + posture) is fixed
    posture[:, 0, 0] = -tr.pelvis_pos[:, 0]
    posture[:, 1, 0] = 6.0 - tr.pelvis_pos[:, 0]
    est = tr.pelvis_pos.copy()
    est[:50, 0] += np.linspace(0, 0.05, 50)      # the estimate slides 5 cm during contact 0
    est[50:, 0] += 0.05
    anchor = np.full(n, -1)
    anchor[:50] = 0
    anchor[50:53] = 0        # 3 frames of latency: anchored while in flight
    anchor[62:] = 1          # 2 frames late at touchdown
    rejected = anchor < 0
    res = TrackResult(est, None, anchor, {"rejected": rejected})
    m = track_metrics(res, tr, posture)
    assert m["flight_frames"] == 10
    assert m["flight_rejected"] == pytest.approx(0.7)
    # precision: anchored frames 1..52 and 62..100 → 52 + 39 = 91; hits 49 + 39 = 88
    assert m["precision"] == pytest.approx(88 / 91)
    # recall: contact frames 1..49 and 60..100 = 90; hits 88
    assert m["recall"] == pytest.approx(88 / 90)
    # skate: contact 0 slides 5 cm · 48/49 by frame 49 (frame 0 excluded from the run? no: run 0..49)
    assert m["skate_max"] == pytest.approx(0.05 * 49 / 49, abs=1e-9)
    assert m["skate"] == pytest.approx((0.05 + 0.0) / 2, abs=1e-9)


def test_summary_and_targets():
    rows = []
    for seed, pct in enumerate([1.0, 3.0, 2.0]):
        rows.append(dict(clip="a", kind="walk/run", noise="orient3", seed=seed, tracker="contact", final_h=pct / 10,
                         rms_h=0.1, pct=pct, final_v=-0.01, precision=1.0, recall=1.0, flight_rejected=float("nan"),
                         skate=0.01, skate_max=0.02, dist=10.0, duration=10.0, diverged=False, flight_frames=0))
    s = summarise(rows)[("a", "orient3", "contact")]
    assert s["pct"] == pytest.approx(2.0) and s["worst_pct"] == 3.0 and s["n"] == 3
    assert target_check({("a", "orient3", "contact"): s}) == []
    s2 = dict(s, pct=2.5)
    assert len(target_check({("a", "orient3", "contact"): s2})) == 1


def test_clip_catalogue_covers_the_data():
    names = {c.name for c in CLIPS}
    assert {"cmu16_15_walk", "cmu16_35_run", "dm_long_walk1", "dm_backflip", "dm_crawl"} <= names
    assert len(CLIPS) == 10
    assert set(TARGET_PCT) == {c.kind for c in CLIPS}


def test_paper_picture_on_the_cmu_trials(shared):
    """Integration with the readers and the simulator (ideal, 64 Hz): the
    paper's sanity bounds — CTKF ends within 5 % of distance on 16_15 and
    3 % on 16_35; LP is worse than CTKF on both; ICT and LP fail on the run
    (constant contact assumed) while the CTKF rejects the velocity update
    through most of the run's flight frames."""
    from core.evaluate import evaluate

    shared("cmu", "16_15.bvh")
    rows = evaluate(clips=CLIPS[:2], trackers=("lp", "ict", "ctkf"), noises=("ideal",), seeds=(0,))
    m = {(r["clip"], r["tracker"]): r for r in rows}
    assert m[("cmu16_15_walk", "ctkf")]["pct"] < 5.0
    assert m[("cmu16_35_run", "ctkf")]["pct"] < 3.0
    for clip in ("cmu16_15_walk", "cmu16_35_run"):
        assert m[(clip, "lp")]["pct"] > m[(clip, "ctkf")]["pct"]
    assert m[("cmu16_35_run", "lp")]["pct"] > 10 and m[("cmu16_35_run", "ict")]["pct"] > 10
    assert m[("cmu16_35_run", "ctkf")]["flight_rejected"] > 0.8


def test_orient_evaluate_cli(shared, tmp_path, capsys):
    from core.cli import main

    shared("cmu", "16_35.bvh")
    out = tmp_path / "acc.md"
    rc = main(["evaluate", "--clips", "cmu16_35_run", "--trackers", "lp,contact", "--noise", "ideal",
               "--seeds", "1", "-o", str(out)])
    assert rc == 0
    text = out.read_text()
    assert "| cmu16_35_run" in text and "| contact |" in text and "| lp |" in text
    assert main(["evaluate", "--clips", "nope"]) == 2
    assert "clip names" in capsys.readouterr().err
