"""The replay page of one file: a reference (the robot at its joint angles beside the person)
or a rollout (the robot, its reference as a ghost, the person when the reference is known)."""

from __future__ import annotations

import html
import sys
from pathlib import Path

from moim.errors import InputError
from moim.motion.reference import FORMAT as REFERENCE_FORMAT
from moim.motion.reference import ReferenceMotion
from moim.motion.rollout import FOLLOW_TOLERANCE_RAD, Rollout, follow_error
from moim.motion.rollout import FORMAT as ROLLOUT_FORMAT

DEFAULT_ROBOT = "iiwa14"


def file_format(path: Path) -> str:
    """The ``format`` of a moim ``.npz`` file (errors name the file)."""
    from moim.io import read_npz

    data = read_npz(path)
    if "format" not in data:
        raise InputError(
            path, f"has no 'format' key: not a {REFERENCE_FORMAT} or {ROLLOUT_FORMAT} file"
        )
    return str(data["format"])


def check_follows(rollout: Rollout, ref: ReferenceMotion, path: Path) -> None:
    """Refuse a reference the rollout did not follow (its ``ref_qpos`` rows are not this
    reference's joint angles at the rows' times)."""
    err = follow_error(rollout, ref)
    if err > FOLLOW_TOLERANCE_RAD:
        raise InputError(
            path,
            f"is not the reference of the rollout (its joint angles differ from the rollout's "
            f"ref_qpos by {err:.3f} rad on average); pass the reference it followed",
        )


def _reference_of(rollout: Rollout, given: Path | None, robot: str) -> ReferenceMotion | None:
    """The rollout's reference: ``given``, else the moim reference file its meta names, where
    that exists (env rollouts name a clip, not a file)."""
    from moim.sources.study_reference import load_any_reference

    if given is not None:
        ref = load_any_reference(given, robot)
        check_follows(rollout, ref, given)
        return ref
    named = Path(str(rollout.meta.get("reference", "")))
    if named.suffix != ".npz" or not named.is_file() or file_format(named) != REFERENCE_FORMAT:
        return None
    try:
        ref = ReferenceMotion.load(named, robot)
        check_follows(rollout, ref, named)
    except InputError as e:
        print(f"moim view: the person is not drawn: {e}", file=sys.stderr)
        return None
    return ref


def file_page(
    path: Path,
    reference: Path | None = None,
    robot: str | None = None,
    source_video: Path | None = None,
) -> bytes:
    """The whole replay page of ``path`` (a reference or rollout ``.npz``), UTF-8."""
    from moim.eval.report_page import source_video_of
    from moim.robots import get_robot
    from moim.viewer import scene as S
    from moim.viewer.page import page_html, replay_markup
    from moim.viewer.video import source_frames

    fmt = file_format(path)
    store = S.ArrayStore()
    if fmt == REFERENCE_FORMAT:
        if reference is not None:
            raise InputError(reference, "--reference is for rollout files; the file is a reference")
        ref = ReferenceMotion.load(path, robot)
        spec = get_robot(ref.robot)
        poser = S.RobotPoser(spec)
        track, src_t = S.reference_track(store, poser, ref)
        what = f"reference of {ref.num_frames} rows at {ref.dt:g} s, {ref.mode}, from {ref.source}"
    elif fmt == ROLLOUT_FORMAT:
        rollout = Rollout.load(path)
        spec = get_robot(robot or DEFAULT_ROBOT)  # as python -m moim.eval --rollout does
        ref = _reference_of(rollout, reference, spec.name)
        if rollout.qpos.shape[1] > spec.num_joints:
            raise InputError(
                path,
                f"the rollout has {rollout.qpos.shape[1]} joints, robot {spec.name} "
                f"{spec.num_joints}: pass --robot NAME of its robot",
            )
        poser = S.RobotPoser(spec)
        name = str(rollout.meta.get("controller", "rollout"))
        track, src_t = S.rollout_track(store, poser, name, rollout, ref)
        what = f"rollout of {rollout.num_steps} rows at {rollout.dt:g} s" + (
            "" if ref is not None else "; no reference found: the person is not drawn"
        )
    else:
        raise InputError(
            path, f"is a {fmt!r} file; expected {REFERENCE_FORMAT} or {ROLLOUT_FORMAT}"
        )
    video_path = source_video or source_video_of(ref)
    video = None
    if video_path is not None and src_t is not None:
        video = source_frames(video_path, {track["name"]: src_t})
    clip = S.clip_json(store, path.stem, [track], video)
    replay = S.replay_json(poser.geometry(store), [clip], store)
    body = (
        f"<h1>moim replay: {html.escape(path.name)}</h1>"
        f'<p class="meta">{html.escape(spec.name)}: {html.escape(what)}</p>'
        f'<section id="replay">{replay_markup()}</section>'
    )
    return page_html(f"moim replay: {path.name}", body, replay).encode("utf-8")
