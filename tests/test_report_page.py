"""report.html and ``moim view``: the page in a real headless Chromium; bad input gets one
clear line and leaves no report.html.

The browser tests skip (one line) where no Chromium is installed; ``make setup`` installs
Debian's ``chromium`` as root.
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from urllib.error import HTTPError
from urllib.request import urlopen

import numpy as np
import pytest
from conftest import bad_output_dirs

from moim.eval import cli
from moim.eval.kinematic import kinematic_rollout
from moim.eval.report import build_report
from moim.eval.report_page import report_body, report_html
from moim.motion.reference import ReferenceMotion
from moim.paths import REPO_ROOT, SAMPLES_DIR
from moim.robots import get_robot
from moim.robots.kinematics import Kinematics
from moim.viewer.browser import Chromium, find_chromium
from moim.viewer.page import REPLAY_DATA_ID

SAMPLE = SAMPLES_DIR / "seed" / "sample_video_reference_improved.npz"  # dt 0.02 s, 1100 rows
VIDEO = SAMPLES_DIR / "videos" / "slp_pose_test_video.mp4"
ROWS = 250  # 5 s of the sample
NAME = "sample_video_h36m17_3d"  # eval names a --rollout's reference by the source it names
LAG = 20  # rows (0.4 s): the 'policy' is late, so the ghost and the robot part
BACKGROUND = (238, 241, 245)  # the replay's clear colour, #eef1f5


@pytest.fixture(scope="module")
def ref():
    return ReferenceMotion.load(SAMPLE)


@pytest.fixture(scope="module")
def rollout_files(ref, tmp_path_factory):
    """A lagging 'policy' and a noisy 'PD replay' over the first 5 s of the sample."""
    d = tmp_path_factory.mktemp("rollouts")
    q = ref.qpos[:ROWS]
    late = np.concatenate([q[:1].repeat(LAG, axis=0), q[:-LAG]])
    noisy = q + np.random.default_rng(0).normal(scale=0.005, size=q.shape)
    kin = Kinematics(get_robot(ref.robot))
    return {
        "policy": kinematic_rollout(ref, late, kinematics=kin).save(d / "policy.npz"),
        "pd_replay": kinematic_rollout(ref, noisy, kinematics=kin).save(d / "pd_replay.npz"),
    }


def _eval_argv(rollout_files, out: Path, *more: str) -> list[str]:
    return [
        *sum((["--rollout", f"{c}={p}"] for c, p in rollout_files.items()), []),
        "--reference",
        str(SAMPLE),
        "--no-video",
        "--out",
        str(out),
        *more,
    ]


@pytest.fixture(scope="module")
def evaluation(rollout_files, tmp_path_factory) -> Path:
    """``python -m moim.eval`` of the saved rollouts, the source video beside them."""
    out = tmp_path_factory.mktemp("eval") / "out"
    rc = cli.main(_eval_argv(rollout_files, out, "--source-video", str(VIDEO)))
    assert rc == 0
    return out


@pytest.fixture(scope="module")
def browser():
    if find_chromium() is None:
        pytest.skip("no Chromium: apt-get install chromium (make setup does it as root)")
    pytest.importorskip("websockets", reason="no websockets (the dev extra) to drive Chromium")
    with Chromium(1280, 900) as b:
        yield b


def _replay_data(page: str) -> dict:
    m = re.search(rf'<script type="application/json" id="{REPLAY_DATA_ID}">(.*?)</script>', page)
    assert m, "no replay data in the page"
    return json.loads(m.group(1))


def _png(data: bytes) -> np.ndarray:
    import cv2

    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    return img[:, :, ::-1]  # RGB


# ---- the page's content (no browser) ---------------------------------------------------------


def test_eval_writes_a_self_contained_report(evaluation):
    page = (evaluation / "report.html").read_text()
    report = json.loads((evaluation / "metrics.json").read_text())
    assert report["summary"][0] in page  # the verdict
    assert f"reference file <code>{SAMPLE}</code>" in page  # matched by its joint angles
    for key, value in report["controllers"]["policy"]["overall"].items():
        assert f">{key}</td>" in page, key
        if isinstance(value, dict):
            assert all(f">{k}</td>" in page for k in value), key
    assert "the study (Table 5.2" in page and "9.1 / 26.4 / 19.6 cm" in page
    assert page.count('src="data:image/png;base64,') == len(report["artifacts"]["plots"]) == 4
    # offline: nothing is fetched from anywhere
    assert not re.search(r"""(src|href)=["']?(https?:)?//""", page)
    assert "import(" not in page and "fetch(" not in page
    data = _replay_data(page)
    (clip,) = data["clips"]
    assert clip["name"] == NAME and [t["name"] for t in clip["tracks"]] == [
        "policy",
        "pd_replay",
    ]
    track = clip["tracks"][0]
    assert track["dt_s"] == pytest.approx(0.04) and track["n"] == ROWS // 2  # 25 keyframes/s
    poses = data["arrays"][track["poses"]]
    assert poses["shape"] == [ROWS // 2, 7, 7]  # 7 moving bodies of the iiwa, pos + quat
    assert data["arrays"][track["person"]]["shape"] == [ROWS // 2, 4, 3]
    # the video frames of the source times shown: one per video frame the 5 s of the sample
    # cover (~2.5 s of its source at the sample's pace)
    import cv2

    cap = cv2.VideoCapture(str(VIDEO))
    fps, count = cap.get(cv2.CAP_PROP_FPS), cap.get(cv2.CAP_PROP_FRAME_COUNT)
    cap.release()
    st = ReferenceMotion.load(SAMPLE).source_time[:ROWS]
    covered = min((st[-1] - st[0]) * fps + 1, count)  # the 1.9 s video ends first
    assert clip["video"]["height"] == 240
    assert abs(len(clip["video"]["frames"]) - covered) <= 2
    assert data["arrays"][track["video_frame"]]["shape"] == [ROWS // 2]
    # the robot is the MJCF's 8 visual meshes (not the collision copies), in its colours
    geoms = data["robot"]["geoms"]
    assert len(geoms) == 8 and {g["type"] for g in geoms} == {"mesh"}
    assert [round(c, 2) for c in geoms[2]["rgba"]] == [1.0, 0.42, 0.04, 1.0]  # link2 orange


def test_keyframes_are_poses_of_mujoco_forward_kinematics(evaluation, rollout_files):
    """Body poses of the page's keyframe k are MuJoCo's for the rollout's row 2k."""
    import base64

    import mujoco

    from moim.motion.rollout import Rollout

    data = _replay_data((evaluation / "report.html").read_text())
    track = data["clips"][0]["tracks"][1]  # pd_replay
    arr = data["arrays"][track["poses"]]
    assert arr["dtype"] == "i2"  # 16-bit steps of 0.1 mm and 1/32767
    raw = np.frombuffer(base64.b64decode(arr["b64"]), "<i2").reshape(arr["shape"])
    poses = raw * np.asarray(arr["scale"])
    r = Rollout.load(rollout_files["pd_replay"])
    model = get_robot("iiwa14").load_model("robot")
    d = mujoco.MjData(model)
    k = 57
    d.qpos[:7] = r.qpos[2 * k]
    mujoco.mj_kinematics(model, d)
    link7 = model.body("link7").id
    assert np.abs(poses[k, -1, :3] - d.xpos[link7]).max() <= 0.5e-4  # [m]
    # 16-bit quaternion components (steps of 1/32767): the dot product within 1e-4 of 1
    assert np.allclose(np.abs(poses[k, -1, 3:] @ d.xquat[link7]), 1.0, atol=1e-4)


def test_new_metric_blocks_show_up_without_code_changes(evaluation):
    """A metric block another stage adds to metrics.json (nested, per reference, or a new
    top-level section) gets rows and a section of its own."""
    report = json.loads((evaluation / "metrics.json").read_text())
    per = report["controllers"]["policy"]["per_reference"][NAME]
    per["robot_vs_person"] = {"wrist_error_m": 0.0123, "elbow_angle_error_rad": 0.25}
    report["controllers"]["policy"]["overall"]["person_share"] = 0.5
    report["person_study"] = {"raters": 3, "agree": [True, False]}
    body = report_body(report, evaluation, [NAME])
    assert ">robot_vs_person</td>" in body and ">wrist_error_m</td><td>1.23 cm</td>" in body
    assert "<td>0.2500 rad</td>" in body and "<td>50.0 %</td>" in body
    assert "<h2>person_study</h2>" in body and "True, False" in body


def test_creased_normals_keep_edges_sharp_and_curves_smooth():
    from moim.viewer.scene import crease_normals

    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    faces = [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1]]
    faces += [[2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]
    v, n, f = crease_normals(corners, np.array(faces))
    assert len(v) == 24 and f.shape == (12, 3)  # each side its own 4 corners
    centre = v[f].mean(axis=1)  # every corner's normal is its side's outward normal
    side = np.rint(2 * (centre - 0.5) / np.abs(2 * (centre - 0.5)).max(axis=1, keepdims=True))
    assert np.array_equal(np.rint(n[f]), np.repeat(side[:, None], 3, axis=1).astype(np.float32))
    # a finely tessellated sphere has no edge: no vertex is split, normals point outwards
    th, ph = np.meshgrid(np.linspace(0.3, np.pi - 0.3, 20), np.linspace(0, 2 * np.pi, 41)[:-1])
    p = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1).reshape(-1, 3)
    idx = np.arange(40 * 20).reshape(40, 20)
    a, b, c, d = idx[:, :-1], np.roll(idx, -1, 0)[:, :-1], np.roll(idx, -1, 0)[:, 1:], idx[:, 1:]
    quads = np.stack([a, b, c, d], -1).reshape(-1, 4)
    tris = np.concatenate([quads[:, [0, 2, 1]], quads[:, [0, 3, 2]]])  # outward, as MuJoCo winds
    v, n, f = crease_normals(p, tris)
    assert len(v) == len(p)
    assert (np.einsum("ij,ij->i", n, v / np.linalg.norm(v, axis=1, keepdims=True)) > 0.99).all()


def test_keyframes_come_at_the_display_rate():
    from moim.viewer.scene import MAX_KEYFRAMES, keyframe_rows

    rows, dt = keyframe_rows(13374, 0.02)  # the sample: every second row, 25 keyframes/s
    assert dt == pytest.approx(0.04) and len(rows) == 6687 and rows[1] == 2
    rows, dt = keyframe_rows(36, 1 / 12)  # slower than the display: every row
    assert len(rows) == 36 and dt == pytest.approx(1 / 12)
    rows, dt = keyframe_rows(10**6, 0.02)  # 5.6 h: fewer keyframes, not a larger page
    assert len(rows) <= MAX_KEYFRAMES and dt == pytest.approx(0.02 * 112)


def test_the_bundled_samples_page_stays_small(ref):
    """The whole sample (267 s at 0.02 s, two controllers): keyframes at the display rate
    keep the page under the issue's 20 MB."""
    kin = Kinematics(get_robot(ref.robot))
    rollouts = {
        "policy": {SAMPLE.stem: kinematic_rollout(ref, ref.qpos, kinematics=kin)},
        "pd_replay": {SAMPLE.stem: kinematic_rollout(ref, ref.qpos + 0.01, kinematics=kin)},
    }
    report = build_report(rollouts, "policy", joint_names=ref.joint_names)
    page = report_html(report, rollouts, {SAMPLE.stem: ref}, kin.spec, Path("."))
    assert len(page.encode()) < 20e6
    track = _replay_data(page)["clips"][0]["tracks"][0]
    assert track["n"] == (ref.num_frames + 1) // 2  # every second row: 25 keyframes/s


# ---- in the browser ---------------------------------------------------------------------------


def _robot_pixels(b: Chromium) -> tuple[np.ndarray, dict]:
    box = b.evaluate("window.moimReplay.robotScreenBox()")
    img = _png(b.screenshot())
    x0, x1, y0, y1 = (int(round(box[k])) for k in ("x0", "x1", "y0", "y1"))
    return img[y0:y1, x0:x1], box


def _rect(b: Chromium, selector: str) -> dict:
    """Where an element is on screen [CSS px]."""
    return b.evaluate(
        f"JSON.parse(JSON.stringify(document.querySelector('{selector}').getBoundingClientRect()))"
    )


def test_report_draws_the_robot_and_the_slider_moves_it(evaluation, browser, tmp_path):
    b = browser
    t0 = time.perf_counter()
    b.navigate((evaluation / "report.html").as_uri())
    b.wait_for("window.moimReplay && window.moimReplay.framesDrawn > 0", 20)
    opened_s = time.perf_counter() - t0
    assert not b.console_errors(), b.console_errors()
    b.evaluate("document.getElementById('replay').scrollIntoView()")
    # the robot alone: no ghost, person or floor in the way
    for name in ("ghost", "person", "floor"):
        b.evaluate(f"window.moimReplay.show('{name}', false)")
    b.evaluate("window.moimReplay.nextFrame()")
    (tmp_path / "robot.png").write_bytes(b.screenshot())
    robot, box = _robot_pixels(b)
    assert robot.shape[0] > 100 and robot.shape[1] > 40, box  # a robot-sized box on screen
    differs = (np.abs(robot.astype(int) - BACKGROUND).max(axis=-1) > 40).mean()
    r, g, bl = (robot[..., i].astype(int) for i in range(3))
    orange = ((r > 170) & (g > 60) & (g < 170) & (bl < 110)).sum()
    assert differs > 0.05 and orange > 300, (differs, orange)  # drawn, with its orange links
    b.evaluate("window.moimReplay.show('robot', false)")
    b.evaluate("window.moimReplay.nextFrame()")
    empty, _ = _robot_pixels(b)
    assert (np.abs(empty.astype(int) - BACKGROUND).max(axis=-1) > 40).mean() < 0.005
    b.evaluate("window.moimReplay.show('robot', true)")

    # a click on the slider, as a mouse does it, moves the replay to that time
    before = b.evaluate("window.moimReplay.state()")
    video_before = b.evaluate("document.querySelector('.mr-video-img').src")
    slider = _rect(b, ".mr-slider")
    b.click(slider["left"] + 0.8 * slider["width"], slider["top"] + slider["height"] / 2)
    b.evaluate("window.moimReplay.nextFrame()")
    after = b.evaluate("window.moimReplay.state()")
    assert after["time"] == pytest.approx(0.8 * after["duration"], abs=0.05 * after["duration"])
    moved = np.linalg.norm(np.subtract(after["bodies"], before["bodies"]), axis=-1).max()
    assert moved > 0.05, moved  # [m]: the wrist moved
    robot_after, _ = _robot_pixels(b)
    same = (
        robot_after.shape == robot.shape
        and (np.abs(robot_after.astype(int) - robot).max(-1) < 30).mean() > 0.97
    )
    assert not same, "the picture did not change"
    assert b.evaluate("document.querySelector('.mr-video-img').src") != video_before
    # the play button plays
    button = _rect(b, ".mr-play")
    b.click(button["left"] + 5, button["top"] + 5)
    time.sleep(0.5)
    assert b.evaluate("window.moimReplay.state().playing")
    assert not b.console_errors(), b.console_errors()
    print(f"report opened and drawn in {opened_s:.2f} s")


def _start_view(*args: str):
    proc = subprocess.Popen(
        [sys.executable, "-m", "moim.cli", "view", *args, "--no-browser"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO_ROOT,
    )
    deadline = time.monotonic() + 60
    lines = []
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        m = re.search(r"serving (http://127\.0\.0\.1:\d+/)", line)
        if m:
            return proc, m.group(1)
    proc.kill()
    raise AssertionError(f"moim view printed no address: {lines} {proc.stderr.read()}")


def test_moim_view_serves_a_rollouts_replay_on_localhost(rollout_files, browser):
    proc, url = _start_view(str(rollout_files["policy"]), "--reference", str(SAMPLE))
    try:
        with urlopen(url, timeout=30) as r:
            page = r.read().decode()
        assert r.status == 200 and REPLAY_DATA_ID in page
        track = _replay_data(page)["clips"][0]["tracks"][0]
        assert track["ghost"] and track["person"]  # the reference was found: ghost and person
        with pytest.raises(HTTPError):
            urlopen(url + "etc/passwd", timeout=30)
        browser.navigate(url)
        browser.wait_for("window.moimReplay && window.moimReplay.framesDrawn > 0", 20)
        assert not browser.console_errors(), browser.console_errors()
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    assert proc.returncode == 130 and "moim view: interrupted" in err


def test_moim_view_of_folders(evaluation, rollout_files, tmp_path):
    """An evaluation folder serves its report.html, a moim run folder its eval/'s, and a
    folder an older moim wrote (no report.html) gets one made from metrics.json + rollouts/."""
    import argparse
    import shutil

    from moim.viewer.cli import load_target

    def target(t: Path):
        return load_target(
            argparse.Namespace(target=t, reference=None, robot=None, source_video=None)
        )

    page, folder, _ = target(evaluation)
    assert folder == evaluation and page == (evaluation / "report.html").read_bytes()
    run = tmp_path / "run"
    shutil.copytree(evaluation, run / "eval")
    assert target(run)[1] == run / "eval"
    old = tmp_path / "old"
    assert cli.main(_eval_argv(rollout_files, old, "--no-html")) == 0
    assert not (old / "report.html").exists()
    with pytest.raises(cli.InputError, match="no rollouts to replay"):
        target(old)
    for c, p in rollout_files.items():  # where an evaluation of a policy keeps them
        (old / "rollouts" / c).mkdir(parents=True)
        shutil.copy(p, old / "rollouts" / c / f"{NAME}.npz")
    page, folder, what = target(old)
    assert "made from metrics.json" in what and not (old / "report.html").exists()
    tracks = _replay_data(page.decode())["clips"][0]["tracks"]
    assert [t["name"] for t in tracks] == ["policy", "pd_replay"] and tracks[0]["person"]


# ---- bad input --------------------------------------------------------------------------------


def _eval(argv, capsys) -> tuple[int, str]:
    rc = cli.main(argv)
    return rc, capsys.readouterr().err


def _one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.fixture(scope="module")
def panda_ref(tmp_path_factory) -> Path:
    """A reference of another robot (the Panda), held still."""
    panda = get_robot("panda")
    q = np.zeros((10, panda.num_joints))
    return ReferenceMotion(
        robot=panda.name,
        joint_names=panda.joints,
        dt=0.02,
        qpos=q,
        site_names=panda.site_names,
        site_pos=Kinematics(panda).sites(q),
        human_points=np.zeros((10, 4, 3)),
        mode="improved",
        source="test",
    ).save(tmp_path_factory.mktemp("panda") / "panda_ref.npz")


def test_bad_rollouts_and_references_leave_no_report(rollout_files, panda_ref, tmp_path, capsys):
    out = tmp_path / "out"
    junk = tmp_path / "corrupt.npz"
    junk.write_bytes(b"PK\x03\x04" + bytes(range(256)) * 4)
    cases = {
        ("--rollout", f"policy={tmp_path / 'nope.npz'}"): "nope.npz: file does not exist",
        ("--rollout", f"policy={junk}"): "corrupt.npz: not a readable .npz file",
    }
    for argv, words in cases.items():
        rc, err = _eval([*argv, "--reference", str(SAMPLE), "--out", str(out)], capsys)
        assert rc == 2 and words in _one_line(err), err
    argv = _eval_argv(rollout_files, out)
    argv[argv.index(str(SAMPLE))] = str(panda_ref)
    rc, err = _eval(argv, capsys)
    assert rc == 2 and "panda_ref.npz: reference is for robot 'panda', not 'iiwa14'" in _one_line(
        err
    )
    assert not out.exists()


def test_unwritable_outputs_leave_no_report(rollout_files, tmp_path, capsys):
    afile, cases = bad_output_dirs(tmp_path)
    for out, words in cases.items():
        rc, err = _eval(_eval_argv(rollout_files, out), capsys)
        assert rc == 2 and words in _one_line(err), err
    # report.html taken by a folder: refused before anything is written
    out = tmp_path / "taken"
    (out / "report.html").mkdir(parents=True)
    rc, err = _eval(_eval_argv(rollout_files, out), capsys)
    assert rc == 2 and "report.html: output is a folder" in _one_line(err)
    assert sorted(p.name for p in out.iterdir()) == ["report.html"]
    assert sorted(tmp_path.iterdir()) == [afile, out]


def test_a_failing_page_leaves_no_partial_report(rollout_files, ref, tmp_path, capsys):
    """The page fails while it is made (a source video that decodes no frame): the report
    already there stays whole, and no half-written one is left."""
    from moim.eval.report_page import write_report_page
    from moim.motion.rollout import Rollout

    out = tmp_path / "out"
    assert cli.main(_eval_argv(rollout_files, out)) == 0
    first = (out / "report.html").read_bytes()
    bad = tmp_path / "no_frames.mp4"  # a real video's first 3 kB: opens, decodes no frame
    bad.write_bytes(VIDEO.read_bytes()[:3000])
    report = json.loads((out / "metrics.json").read_text())
    rollouts = {c: {NAME: Rollout.load(p)} for c, p in rollout_files.items()}
    with pytest.raises(cli.InputError, match="no_frames.mp4: .*source video"):
        write_report_page(
            out, report, rollouts, {SAMPLE.stem: ref}, get_robot("iiwa14"), {NAME: bad}
        )
    assert (out / "report.html").read_bytes() == first
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "plots", "report.html"]


def test_moim_view_bad_targets_get_one_line(rollout_files, panda_ref, tmp_path, capsys):
    from moim.cli import main

    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    human = SAMPLES_DIR / "seed" / "sample_video_h36m17_3d.npz"
    other_motion = tmp_path / "other.npz"
    ref = ReferenceMotion.load(SAMPLE)
    ref.qpos = ref.qpos[::-1].copy()  # another motion, same robot
    ref.save(other_motion)
    cases = {
        (str(tmp_path / "nope"),): "does not exist (expected an evaluation folder",
        (str(tmp_path),): "no report.html or metrics.json here or in eval/",
        (str(junk),): "junk.npz: not an .npz file",
        (str(human),): "has no 'format' key",
        (str(rollout_files["policy"]), "--reference", str(other_motion)): (
            "other.npz: is not the reference of the rollout"
        ),
        (str(rollout_files["policy"]), "--reference", str(panda_ref)): (
            "panda_ref.npz: reference is for robot 'panda', not 'iiwa14'"
        ),
        (str(SAMPLE), "--port", "70000"): "--port must be in 0..65535",
    }
    for argv, words in cases.items():
        rc = main(["view", *argv, "--no-browser"])
        err = capsys.readouterr().err
        assert rc == 2 and words in _one_line(err), (argv, err)
