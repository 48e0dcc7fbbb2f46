"""``orient track`` end to end on a written take (analytic jump scenario)."""

from __future__ import annotations

import numpy as np

import trackers_synth as S
from core import quat as Q
from core.body import N_SEGMENTS
from core.cli import main
from core.take import GRAVITY, Take, Truth


def _write(tmp_path, truth=True):
    from core.takefile import write_take

    sc = S.ballistic_jump()
    n = len(sc["pos"])
    quat = np.tile(Q.IDENTITY, (n, N_SEGMENTS, 1))
    tr = Truth(times=sc["times"], pelvis_pos=sc["pos"], pelvis_vel=sc["vel"], seg_quat=quat,
               contacts=sc["contacts"], point_names=sc["body"].point_names) if truth else None
    take = Take(rate=64.0, frame_index=np.arange(n) + 1000, quat=quat, valid=np.ones((n, N_SEGMENTS), bool),
                acc=sc["acc"] - GRAVITY, acc_valid=np.ones(n, bool), body=sc["body"],
                header={"start_pos": [0.0, 0.0, 1.0]}, truth=tr)
    path = tmp_path / "jump.otake"
    write_take(path, take)
    return path, sc


def test_orient_track_csv(tmp_path):
    path, sc = _write(tmp_path)
    out = tmp_path / "track.csv"
    cont = tmp_path / "contacts.csv"
    assert main(["track", str(path), "--tracker", "int", "-o", str(out), "--contacts", str(cont)]) == 0
    lines = out.read_text().splitlines()
    assert lines[0] == "t,x,y,z"
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert data.shape == (len(sc["pos"]), 4)
    np.testing.assert_allclose(data[:, 0], np.arange(len(data)) / 64.0, atol=1e-6)   # from the take's start
    np.testing.assert_allclose(data[0, 1:], sc["pos"][0], atol=1e-6)                # truth start
    assert cont.read_text().splitlines()[0].split(",")[0] == "t"
    assert main(["track", str(path), "--tracker", "contact", "-o", str(out), "--contacts", str(cont)]) == 0
    hdr = cont.read_text().splitlines()[0].split(",")
    assert hdr[1:] == sc["body"].point_names


def test_orient_track_ict_without_truth_is_a_clear_error(tmp_path, capsys):
    path, _ = _write(tmp_path, truth=False)
    rc = main(["track", str(path), "--tracker", "ict", "-o", str(tmp_path / "t.csv")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "truth" in err and "Traceback" not in err


def test_orient_track_tracker_param_reaches_the_tracker(tmp_path):
    """--tracker-param NAME=VALUE is the tracker's own keyword: the CSV
    equals the Python API's result with that parameter (two_pass=true) and
    differs from the default where the parameter changes the path."""
    from core.takefile import read_take
    from core.trackers import track_take

    path, sc = _write(tmp_path)
    take = read_take(path)
    for extra, kw in (([], {}), (["--tracker-param", "two_pass=true"], {"two_pass": True}),
                      (["--tracker-param", "r_pos=0.2", "--tracker-param", "gate=2"], {"r_pos": 0.2, "gate": 2})):
        out = tmp_path / "t.csv"
        assert main(["track", str(path), "-o", str(out), "--tracker", "contact"] + extra) == 0
        data = np.loadtxt(out, delimiter=",", skiprows=1)
        np.testing.assert_allclose(data[:, 1:], track_take(take, "contact", **kw).pos, atol=1e-6)
    # without --tracker: the default, body (its own parameter too)
    for extra, kw in (([], {}), (["--tracker-param", "r_pos=0.2"], {"r_pos": 0.2})):
        out = tmp_path / "t.csv"
        assert main(["track", str(path), "-o", str(out)] + extra) == 0
        data = np.loadtxt(out, delimiter=",", skiprows=1)
        np.testing.assert_allclose(data[:, 1:], track_take(take, "body", **kw).pos, atol=1e-6)
    assert np.abs(track_take(take, "body", r_pos=0.2).pos - track_take(take, "body").pos).max() > 1e-4
    default = track_take(take, "contact").pos
    assert np.abs(track_take(take, "contact", r_pos=0.2, gate=2).pos - default).max() > 1e-4
    # the jump's early touchdown, which the two-pass re-labelling removes, changes the path
    assert np.abs(track_take(take, "contact", two_pass=True).pos - default).max() > 1e-3


def test_orient_track_unknown_or_malformed_tracker_param_is_one_clear_error(tmp_path, capsys):
    path, _ = _write(tmp_path)
    for bad, words in ((["--tracker", "contact", "--tracker-param", "no_such=1"], ("no_such", "parameter of the contact tracker", "two_pass")),
                       (["--tracker", "ctkf", "--tracker-param", "two_pass=1"], ("two_pass", "ctkf")),
                       (["--tracker", "contact", "--tracker-param", "gate"], ("NAME=VALUE", "gate")),
                       (["--tracker", "contact", "--tracker-param", "gate=abc"], ("gate", "abc", "accepts")),
                       (["--tracker", "contact", "--tracker-param", "gate=-1"], ("gate", "-1", "must be ≥ 0")),
                       (["--tracker", "contact", "--tracker-param", "p_lock=0.2"], ("p_lock", "p_release ≤ p_lock")),
                       # parameters of variants that left the code are unknown names now
                       (["--tracker", "contact", "--tracker-param", "vertical=lock"], ("vertical", "parameter of the contact tracker")),
                       (["--tracker", "contact", "--tracker-param", "slide_v=0.5"], ("slide_v", "parameter of the contact tracker")),
                       (["--tracker", "contact", "--tracker-param", "two_pass=maybe"], ("two_pass", "true or false", "maybe")),
                       (["--tracker", "contact", "--tracker-param", "start_pos=1"], ("start_pos", "parameter of the contact tracker")),
                       # the default (body) does not offer the contact tracker's offline opt-ins
                       (["--tracker-param", "no_such=1"], ("no_such", "parameter of the body tracker", "sigma_e")),
                       (["--tracker-param", "two_pass=true"], ("two_pass", "parameter of the body tracker"))):
        rc = main(["track", str(path), "-o", str(tmp_path / "t.csv")] + bad)
        assert rc == 2
        err = capsys.readouterr().err
        assert err.count("error") == 1 and "Traceback" not in err, err
        for w in words:
            assert w in err, (w, err)


def test_fixed_label_is_reachable_as_a_tracker_param(tmp_path):
    """The opt-in offline trackers are ContactTracker parameters, so the
    command lines and the sidebar reach them: fixed_label=true equals
    core.trackers.fixed_label.fixed_label_run on the same take and differs
    from the default's path (two_pass: test above)."""
    from core.takefile import read_take
    from core.trackers import track_take
    from core.trackers.contact import ContactTracker
    from core.trackers.fixed_label import fixed_label_run
    from core.trackers import start_state

    path, sc = _write(tmp_path)
    take = read_take(path)
    out = tmp_path / "fl.csv"
    assert main(["track", str(path), "-o", str(out), "--tracker", "contact", "--tracker-param", "fixed_label=true"]) == 0
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    sp, sv = start_state(take)
    trk = ContactTracker(take.body, take.rate, start_pos=sp, start_vel=sv, sigma_vel0=0.1)
    ref = fixed_label_run(trk, take.posture(), take.pelvis_acc_world(), 1.0 / take.rate, take.pelvis_ok())
    np.testing.assert_allclose(data[:, 1:], ref.pos, atol=1e-6)
    assert np.abs(ref.pos - track_take(take, "contact").pos).max() > 1e-3
    # (this file's take keeps every segment at identity, so its posture is not the
    # jump's: the smoother's accuracy is tested in test_trackers.py on real scenarios)
