"""The generalisation protocol: which motions a policy trains on and which it never sees.

Training, three sets (:data:`TRAIN_SETS`): ``three`` = the study's own video sample + DeepMimic
dance_a + dance_b (:data:`TRAIN`, the protocol's set from the start); ``eight`` = those and
DeepMimic punch, kick, run, spin and spinkick (:data:`MORE_TRAIN`), the shipped general
policy's set; ``fourteen`` = the eight and the six other DeepMimic clips (backflip, cartwheel,
crawl, getup_facedown, getup_faceup, roll: :data:`WHOLE_BODY_TRAIN`). Unseen: the C3D box
lift, the BVH jump, DeepMimic walk and jump, and the two bundled videos. All come from
``data/samples/`` (PROVENANCE.md there) and are retargeted with moim's improved mode.
:func:`prepare` writes the reference files once and reuses them afterwards.
"""

from __future__ import annotations

from pathlib import Path

from moim.paths import SAMPLES_DIR


def _deepmimic(*clips: str) -> dict[str, Path]:
    """``deepmimic_<clip>`` -> the bundled ``humanoid3d_<clip>.txt`` of each clip."""
    return {f"deepmimic_{c}": SAMPLES_DIR / "deepmimic" / f"humanoid3d_{c}.txt" for c in clips}


TRAIN: dict[str, Path] = {
    "sample": SAMPLES_DIR / "seed" / "sample_video_h36m17_3d.npz",
    "deepmimic_dance_a": SAMPLES_DIR / "deepmimic" / "humanoid3d_dance_a.txt",
    "deepmimic_dance_b": SAMPLES_DIR / "deepmimic" / "humanoid3d_dance_b.txt",
}
# More training motions (none of them unseen): at the same training budget the policy trained
# on all eight tracks the unseen motions better than on the three (BENCHMARKS.md).
MORE_TRAIN: dict[str, Path] = _deepmimic("punch", "kick", "run", "spin", "spinkick")
# The other DeepMimic clips, whole-body moves (none of them unseen).
WHOLE_BODY_TRAIN: dict[str, Path] = _deepmimic(
    "backflip", "cartwheel", "crawl", "getup_facedown", "getup_faceup", "roll"
)
TRAIN_SETS: dict[str, dict[str, Path]] = {
    "three": TRAIN,
    "eight": {**TRAIN, **MORE_TRAIN},
    "fourteen": {**TRAIN, **MORE_TRAIN, **WHOLE_BODY_TRAIN},
}
UNSEEN: dict[str, Path] = {
    "c3d_box_lift": SAMPLES_DIR / "mocap" / "pyomeca_markers_analogs.c3d",
    "bvh_jump": SAMPLES_DIR / "mocap" / "xia_neutral_16_000.bvh",
    "deepmimic_walk": SAMPLES_DIR / "deepmimic" / "humanoid3d_walk.txt",
    "deepmimic_jump": SAMPLES_DIR / "deepmimic" / "humanoid3d_jump.txt",
    "video_bodypose3d": SAMPLES_DIR / "videos" / "bodypose3d_cam0_test.mp4",
    "video_slp": SAMPLES_DIR / "videos" / "slp_pose_test_video.mp4",
}
# The bundled sample is already retargeted (moim retarget of TRAIN["sample"]).
SAMPLE_REFERENCE = SAMPLES_DIR / "seed" / "sample_video_reference_improved.npz"

# The study's Table 5.2 over its three evaluation motions [m].
STUDY_TABLE = {
    "delta_end_eff_m": (0.091, 0.264, 0.196),
    "delta_mpjpe_m": (0.057, 0.163, 0.094),
}


def prepare(ref_dir: str | Path, names: list[str] | None = None) -> dict[str, Path]:
    """Reference files ``<ref_dir>/<name>.npz`` of the protocol's motions (all, or
    ``names``), made by improved retargeting (and ``moim extract`` for videos) when missing."""
    import shutil

    from moim.retarget import retarget
    from moim.sources import load_motion

    ref_dir = Path(ref_dir)
    ref_dir.mkdir(parents=True, exist_ok=True)
    sources = {k: p for s in TRAIN_SETS.values() for k, p in s.items()} | UNSEEN
    out: dict[str, Path] = {}
    for name in names or list(sources):
        ref = ref_dir / f"{name}.npz"
        if not ref.exists():
            src = sources[name]
            if name == "sample":
                shutil.copyfile(SAMPLE_REFERENCE, ref)
            elif src.suffix == ".mp4":
                from moim.pose.extract import extract_video

                motion = extract_video(src, progress=False).motion
                retarget(motion, mode="improved").save(ref)
            else:
                retarget(load_motion(src), mode="improved").save(ref)
        out[name] = ref
    return out
