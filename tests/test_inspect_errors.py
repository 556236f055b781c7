"""``moim inspect``: bad JSON files and run folders get an error naming the file, every moim
format it writes has a summary (moim.rollout included), and ``| head`` ends quietly."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from moim.cli import main as moim_main
from moim.motion.rollout import Rollout
from moim.paths import DATA_DIR


def _inspect(capsys, *argv) -> tuple[int, str, str]:
    rc = moim_main(["inspect", *map(str, argv)])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.mark.parametrize(
    ("text", "words"),
    [
        (b"", "file is empty"),
        (b"  \n", "file is empty"),
        (b"{bad", "not valid JSON"),
        (b"[1, 2]", "expected a JSON object"),
        (b'"text"', "expected a JSON object"),
        (b"\xff\xfe\x00binary", "not UTF-8"),
    ],
)
def test_bad_json_file_named(tmp_path, capsys, text, words):
    path = tmp_path / "metrics.json"
    path.write_bytes(text)
    rc, _, err = _inspect(capsys, path)
    assert rc == 2 and str(path) in err and words in err, err


@pytest.mark.parametrize(("text", "words"), [(b"{", "not valid JSON"), (b"[]", "got a list")])
def test_run_folder_with_bad_config_named(tmp_path, capsys, text, words):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_bytes(text)
    rc, _, err = _inspect(capsys, run)
    assert rc == 2 and str(run / "config.json") in err and words in err, err


def _rollout(t: int = 50) -> Rollout:
    rng = np.random.default_rng(0)
    q = rng.normal(size=(t, 7)) * 0.1
    sites = rng.normal(size=(t, 4, 3))
    links = rng.normal(size=(t, 5, 3))
    ref_sites = sites.copy()
    ref_sites[:, 3, 0] += 0.01  # end effector 1 cm off in every row
    return Rollout(
        dt=0.02,
        qpos=q,
        qvel=np.zeros((t, 7)),
        torque=np.full((t, 7), 10.0),
        torque_limit=np.full(7, 40.0),
        site_pos=sites,
        link_pos=links,
        ref_qpos=q + 0.002,
        ref_qvel=np.zeros((t, 7)),
        ref_site_pos=ref_sites,
        ref_link_pos=links,
        reward_terms={"ee_pos": np.full(t, 0.5)},
        meta={"controller": "policy", "reference": "ref.npz"},
    )


def test_rollout_file_summarised(tmp_path, capsys):
    path = _rollout().save(tmp_path / "rollout.npz")
    rc, out, err = _inspect(capsys, "--json", path)
    assert rc == 0, err
    s = json.loads(out)
    assert s["kind"] == "Rollout" and s["steps"] == 50 and s["dt_s"] == 0.02
    assert s["controller"] == "policy" and s["reference"] == "ref.npz"
    assert s["ee_error_m"]["mean"] == pytest.approx(0.01)
    assert s["joint_error_rad"]["max"] == pytest.approx(0.002)
    assert s["mpjpe_m"]["max"] == 0.0 and s["torque_peak_fraction_of_limit"] == 0.25
    assert s["reward_terms_mean"] == {"ee_pos": 0.5}
    rc, out, _ = _inspect(capsys, path)
    assert rc == 0 and "kind: Rollout" in out and "ee_error_m:" in out


def test_broken_rollout_files_name_the_file(tmp_path, capsys):
    good = _rollout().save(tmp_path / "good.npz")
    arrays = dict(np.load(good))
    cases = {
        "short.npz": {**arrays, "qvel": arrays["qvel"][:10]},  # 10 rows of 50
        "flat.npz": {**arrays, "qpos": arrays["qpos"][:, 0]},
        "meta.npz": {**arrays, "meta": np.array("{not json")},
    }
    for name, data in cases.items():
        np.savez(tmp_path / name, **data)
        rc, _, err = _inspect(capsys, tmp_path / name)
        assert rc == 2 and str(tmp_path / name) in err and "<Rollout>" not in err, err


def test_policy_and_metrics_files_summarised(capsys):
    policy = DATA_DIR / "policies" / "iiwa14_improved_general"
    rc, out, err = _inspect(capsys, "--json", policy / "policy.json")
    assert rc == 0 and json.loads(out)["kind"] == "policy", err
    rc, out, err = _inspect(capsys, "--json", policy / "metrics.jsonl")
    s = json.loads(out)
    assert rc == 0 and s["kind"] == "json lines" and s["entries"] >= 1 and "steps" in s["last"]
    rc, out, _ = _inspect(capsys, "--json", policy)
    assert rc == 0 and json.loads(out)["kind"] == "run folder"


def test_bad_jsonl_named(tmp_path, capsys):
    path = tmp_path / "metrics.jsonl"
    path.write_text('{"steps": 1}\n[2]\n')
    rc, _, err = _inspect(capsys, path)
    assert rc == 2 and str(path) in err and "line 2" in err, err
    path.write_text("")
    rc, _, err = _inspect(capsys, path)
    assert rc == 2 and "file is empty" in err, err


@pytest.mark.parametrize("as_json", [False, True])
def test_closed_pipe_ends_quietly(tmp_path, as_json):
    """``moim inspect BIG | head -1``: no BrokenPipeError traceback, SIGPIPE's status."""
    big = tmp_path / "big.json"
    big.write_text(json.dumps({f"key{i}": i for i in range(50_000)}))  # > a pipe buffer
    cmd = [sys.executable, "-m", "moim.cli", "inspect", *(["--json"] if as_json else []), str(big)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout.readline()  # the reader takes one line and goes away
    proc.stdout.close()
    err = proc.stderr.read().decode()
    rc = proc.wait(timeout=60)
    assert "Traceback" not in err and "BrokenPipe" not in err, err
    assert rc == 141
