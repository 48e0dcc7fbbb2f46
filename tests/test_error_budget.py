"""The error-budget bench's building blocks (bench/bench_error_budget.py):
the heading/tilt split of an orientation error, the along/cross-track split
of a final error, and the variant takes — each against an analytic answer."""

from __future__ import annotations

import math
from dataclasses import replace
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import shared_path
from core import quat as Q
from core.take import GRAVITY, PELVIS

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import bench_error_budget as B  # noqa: E402

Z = np.array([0.0, 0.0, 1.0])


def test_twist_swing_split_is_heading_then_tilt():
    rng = np.random.default_rng(3)
    q = Q.normalize(rng.normal(size=(500, 4)))
    t, s = B.twist_swing_z(q)
    # q = twist ⊗ swing (as rotations)
    assert np.allclose(Q.angle_between(Q.mul(t, s), q), 0.0, atol=1e-6)  # arccos near 1
    # twist is about world Z, swing about a horizontal axis
    assert np.allclose(t[:, 1:3], 0.0) and np.allclose(s[:, 3], 0.0, atol=1e-12)
    # the swing angle is the gravity-direction error seen from the sensor:
    # angle between q⁻¹·Z and Z
    gz = Q.rotate_inv(q, Z)
    tilt = np.arccos(np.clip(gz @ Z, -1, 1))
    assert np.allclose(Q.angle_between(s, Q.IDENTITY), tilt, atol=1e-7)
    # a pure heading rotation has no tilt and its own angle as heading
    psi = rng.uniform(-3, 3, 50)
    t2, s2 = B.twist_swing_z(Q.from_axis_angle(Z, psi))
    assert np.allclose(B.heading_angle(t2), psi, atol=1e-12)
    assert np.allclose(Q.angle_between(s2, Q.IDENTITY), 0.0, atol=1e-7)


def test_chord_split_of_a_rotated_track():
    # a track rotated by ψ about its start: along = L(cos ψ − 1),
    # cross = L sin ψ, rot = ψ
    s = np.linspace(0, 1, 200)
    truth = np.stack([3 + 10 * s, -2 + 4 * s ** 2, 0.9 + 0 * s], axis=1)
    psi = math.radians(2.5)
    pos = truth.copy()
    pos[:, :2] = truth[0, :2] + (truth[:, :2] - truth[0, :2]) @ np.array(
        [[math.cos(psi), math.sin(psi)], [-math.sin(psi), math.cos(psi)]])
    al, cr, L, rot = B.chord_split(pos, truth)
    assert L == pytest.approx(math.hypot(10, 4))
    assert rot == pytest.approx(psi, abs=1e-12)
    assert al == pytest.approx(L * (math.cos(psi) - 1), abs=1e-9)
    assert cr == pytest.approx(L * math.sin(psi), abs=1e-9)


@pytest.fixture(scope="module")
def run_takes():
    from core import evaluate as E
    from core.sim import simulate

    shared_path("cmu", "16_35.bvh")
    spec = {c.name: c for c in E.CLIPS}["cmu16_35_run"]
    clip = E.load_clip(spec)
    return simulate(clip, "ideal"), simulate(clip, "consumer", seed=1)


def test_variant_takes_isolate_what_they_claim(run_takes):
    ideal, full = run_takes
    v = B.variant_takes(full, ideal)
    _, _, _, h_full, _ = B.orientation_error(full.quat, ideal.quat)
    # heading only: no tilt at all, the full take's heading errors exactly
    _, _, _, h, tilt = B.orientation_error(v["heading only"].quat, ideal.quat)
    assert np.abs(tilt).max() < 1e-6 and np.allclose(h, h_full, atol=1e-9)
    # its segments' gravity direction is the truth's
    sq, tq = v["heading only"].segment_quat(), ideal.segment_quat()
    assert np.allclose(Q.rotate_inv(sq, Z), Q.rotate_inv(tq, Z), atol=1e-6)
    # tilt only: no heading error, the full take's tilt
    _, _, _, h2, tilt2 = B.orientation_error(v["tilt only"].quat, ideal.quat)
    _, _, _, _, tilt_full = B.orientation_error(full.quat, ideal.quat)
    assert np.abs(h2).max() < 1e-6 and np.allclose(tilt2, tilt_full, atol=1e-9)
    # exact world acc: the tracker's acceleration is the truth's
    assert np.allclose(v["exact world acc"].pelvis_acc_world(), ideal.pelvis_acc_world(), atol=1e-9)
    # acc only: truth posture, the preset's accelerometer rotated by the truth
    assert np.allclose(v["acc only"].posture(), ideal.posture(), atol=1e-9)
    a = Q.rotate(ideal.quat[:, PELVIS], full.acc) + GRAVITY
    assert np.allclose(v["acc only"].pelvis_acc_world(), a, atol=1e-9)
    # the consumer preset really has an orientation error to split
    assert math.degrees(np.sqrt(np.mean(h_full ** 2))) > 1.0


def test_common_heading_rotation_rotates_the_track(run_takes):
    """Every device rotated by ψ about world Z (a shared heading bias, sensor
    data unchanged) is the same motion seen in a rotated world: the contact
    tracker's output must be the ideal output rotated by ψ about the start,
    and the added error must be the cross-track ≈ ψ·chord the budget uses as
    the heading signature."""
    from core.trackers import track_take

    ideal, _ = run_takes
    psi = math.radians(3.0)
    qz = Q.from_axis_angle(Z, psi)
    rot = B.derived_take(ideal, Q.mul(qz, ideal.quat), ideal.calibration["mount"], ideal.acc, "rot")
    s = ideal.truth.pelvis_pos[0]
    # the tracker starts from the true start velocity: rotate it too, so the
    # whole input is the rotated motion
    rot.truth = replace(ideal.truth, pelvis_pos=s + Q.rotate(qz, ideal.truth.pelvis_pos - s),
                        pelvis_vel=Q.rotate(qz, ideal.truth.pelvis_vel))
    p0 = np.asarray(track_take(ideal, "contact").pos)
    p1 = np.asarray(track_take(rot, "contact").pos)
    expect = s + Q.rotate(qz, p0 - s)
    assert np.abs(p1 - expect).max() < 1e-3  # vs ≈ 0.19 m moved by the rotation
    # the budget's figures of this pure heading bias, against the unrotated truth
    tp = ideal.truth.pelvis_pos
    al0, cr0, L, rot0 = B.chord_split(p0, tp)
    al1, cr1, _, rot1 = B.chord_split(p1, tp)
    assert rot1 - rot0 == pytest.approx(psi, abs=1e-3)
    dist = float(np.sum(np.linalg.norm(np.diff(tp[:, :2], axis=0), axis=1)))
    u = (tp[-1, :2] - s[:2]) / L
    rows = [{"contact": {"err": p[-1, :2] - tp[-1, :2], "u": u, "dist": dist, "chord": L, "rot": math.degrees(r)}}
            for p, r in ((p0, rot0), (p1, rot1))]
    B.add_vs_ideal(rows[1], rows[0], ("contact",))
    assert rows[1]["contact"]["add_rot"] == pytest.approx(3.0, abs=0.06)
    w = p0[-1, :2] - s[:2]
    # |(R(ψ) − I) w| = 2 sin(ψ/2) |w|; its cross-chord part ≈ sin ψ (w·u)
    assert rows[1]["contact"]["add"] == pytest.approx(100 * 2 * math.sin(psi / 2) * np.linalg.norm(w) / dist,
                                                      rel=1e-3)
    assert rows[1]["contact"]["add_cross"] == pytest.approx(100 * math.sin(psi) * float(w @ u) / dist, rel=0.05)
    rot.truth = ideal.truth
    assert B.measure(rot, ideal.quat, ("contact",))["leg_hd"] == pytest.approx(3.0, abs=1e-3)


def test_oracle_anchor_uses_the_posture_and_tracks_a_rotation(run_takes):
    """The oracle anchor tracker integrates the take's posture (not the
    truth): on the ideal take its error is the clip's own contact slip
    (small but not zero), and a shared heading bias ψ rotates its track by
    ψ about the start."""
    ideal, full = run_takes
    tp = ideal.truth.pelvis_pos
    p0 = B.oracle_track(ideal)
    dist = float(np.sum(np.linalg.norm(np.diff(tp[:, :2], axis=0), axis=1)))
    e0 = np.linalg.norm(p0[-1, :2] - tp[-1, :2]) / dist
    assert 1e-4 < e0 < 0.1
    psi = math.radians(4.0)
    qz = Q.from_axis_angle(Z, psi)
    rot = B.derived_take(ideal, Q.mul(qz, ideal.quat), ideal.calibration["mount"], ideal.acc, "rot")
    s = tp[0]
    # the whole motion rotated (the run starts in flight: the held start
    # velocity must turn too)
    rot.truth = replace(ideal.truth, pelvis_pos=s + Q.rotate(qz, tp - s),
                        pelvis_vel=Q.rotate(qz, ideal.truth.pelvis_vel),
                        seg_quat=Q.mul(qz, ideal.truth.seg_quat))
    p1 = B.oracle_track(rot)
    expect = s + Q.rotate(qz, p0 - s)
    assert np.abs(p1[:, :2] - expect[:, :2]).max() < 1e-9
    # and the consumer take's posture moves it (it is not reading the truth)
    assert np.abs(B.oracle_track(full) - p0).max() > 1e-3


def test_shared_heading_variant_has_one_heading_per_frame(run_takes):
    ideal, full = run_takes
    v = B.variant_takes(full, ideal)["shared heading"]
    _, _, _, h, tilt = B.orientation_error(v.quat, ideal.quat)
    _, _, _, h_full, tilt_full = B.orientation_error(full.quat, ideal.quat)
    assert np.allclose(h, h.mean(axis=1, keepdims=True), atol=1e-9)
    assert np.allclose(h[:, 0], h_full.mean(axis=1), atol=1e-9)
    assert np.allclose(tilt, tilt_full, atol=1e-6)


def test_write_generated_keeps_the_hand_written_text(tmp_path):
    """--write replaces only what is between the markers, on each page."""
    doc = tmp_path / "page.md"
    doc.write_text(f"# Title\n\nhand text\n\n{B.BEGIN}\nold run\n{B.END}\n\nafter\n", encoding="utf-8")
    B.write_generated(doc, "new run\n", "unused")
    assert doc.read_text(encoding="utf-8") == f"# Title\n\nhand text\n\n{B.BEGIN}\nnew run\n{B.END}\n\nafter\n"
    fresh = tmp_path / "new.md"
    B.write_generated(fresh, "rows\n", "Error budget by clip")
    assert fresh.read_text(encoding="utf-8") == f"# Error budget by clip\n\n{B.BEGIN}\nrows\n{B.END}\n"
    assert {B.DOC.name, B.DOC_BREAKDOWN.name} == {"error-budget.md", "error-budget-breakdown.md"}
    for page in (B.DOC, B.DOC_BREAKDOWN):
        text = page.read_text(encoding="utf-8")
        assert text.count(B.BEGIN) == 1 and text.count(B.END) == 1, page.name
