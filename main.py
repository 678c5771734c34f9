"""DNO Studio entry point: a thin dispatcher.

    python main.py [FILE] [--prior P]          the editor window (FILE: a motion or a .dno project;
                                               without one, the shipped default motion)
    python main.py --headless --ui [--open FILE] [--demo drag|path|obstacle] [--size WxH] --screenshot OUT.png
                                               the whole editor UI rendered without a display
    python main.py --headless --open FILE [--frame N] [--size 1280x720] --screenshot OUT.png
    python main.py --headless --open FILE --frames A:B [--size WxH] --video OUT.mp4
    python main.py --sample [sampling options] samples from the prior (python -m dno.prior.sample); also
                                               what runs when there is no display

FILE is a BVH (.bvh / .bvh.gz), a joints .npy (F, 22, 3) or (22, 3), or a features .npy (F, 263).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def parse_size(text: str) -> tuple[int, int]:
    """'1280x720' -> (1280, 720)."""
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 1280x720, got {text!r}") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise argparse.ArgumentTypeError(f"size {w}x{h} is outside 16..8192 pixels per side")
    return w, h


def parse_frames(text: str) -> tuple[int | None, int | None]:
    """'A:B' -> (A, B), a half-open frame range; either end may be empty ('10:', ':40')."""
    try:
        a, b = text.split(":")
        return (int(a) if a else None, int(b) if b else None)
    except ValueError:
        raise argparse.ArgumentTypeError(f"frames must look like A:B (e.g. 0:120), got {text!r}") from None


def load_joints(path: Path) -> np.ndarray:
    """Joints (F, 22, 3) float32 of a motion file, read as the editor imports it (editing.files)."""
    from editing import EditError
    from editing.files import read_joints

    if not path.exists():
        raise SystemExit(f"error: {path} does not exist")
    try:
        return read_joints(path)
    except EditError as exc:
        raise SystemExit(f"error: {exc}") from exc


def _frame_range(spec: tuple[int | None, int | None], count: int) -> range:
    a, b = spec
    r = range(count)[slice(a, b)]
    if len(r) == 0:
        raise SystemExit(f"error: frames {a}:{b} select nothing from a motion of {count} frames")
    return r


def headless(args: argparse.Namespace) -> int:
    """Render a screenshot and/or a playback video of a motion file without a display."""
    from dno.motion import skeleton as sk
    from render import HeadlessRenderer, HeadlessUnavailable, mannequin, save_png
    from render.playback import PlaybackStyle, motion_scene

    if args.script is not None:  # run the script on an editing session; render its result if asked
        from editing.script import script_joints

        joints = script_joints(args.script, args.open, args.prior)
        if joints is None or (args.screenshot is None and args.video is None):
            return 0
    elif args.open is None:
        raise SystemExit("error: --headless needs --open FILE (or --script FILE)")
    if args.screenshot is None and args.video is None:
        raise SystemExit("error: --headless needs --screenshot OUT.png and/or --video OUT.mp4")
    if args.script is None:
        joints = load_joints(args.open)
    frame = args.frame if args.frame >= 0 else len(joints) + args.frame
    if not 0 <= frame < len(joints):
        raise SystemExit(f"error: --frame {args.frame} is outside the motion's {len(joints)} frames")
    figure = mannequin(sk.JOINT_NAMES, sk.PARENTS)
    offsets = tuple(o for k in range(1, args.onion + 1) for o in (-3 * k, 3 * k))
    style = PlaybackStyle(onion=tuple(sorted(offsets)))
    try:
        hr = HeadlessRenderer(args.size)
    except HeadlessUnavailable as exc:
        raise SystemExit(f"error: {exc}") from exc
    with hr:
        if args.screenshot is not None:
            camera = _portrait(joints[frame])
            out = save_png(args.screenshot, hr.render(motion_scene(joints, frame, sk.PARENTS, figure, camera, style)))
            print(f"wrote {out} (frame {frame} of {len(joints)}, {args.size[0]}x{args.size[1]})")
        if args.video is not None:
            write_video(hr, joints, _frame_range(args.frames, len(joints)), figure, style, args.video, sk.FPS)
    return 0


def _portrait(pose: np.ndarray, **framing):
    """render.playback.portrait_camera of a pose (22, 3), facing the way its hips say."""
    from dno.motion.skeleton import JOINT_NAMES
    from render.playback import facing_yaw, portrait_camera

    hips = JOINT_NAMES.index("left_hip"), JOINT_NAMES.index("right_hip")
    return portrait_camera(pose, facing_yaw(pose, *hips), **framing)


def write_video(hr, joints: np.ndarray, frames: range, figure, style, path: Path, fps: int) -> None:
    """Encode the played frames as H.264 MP4 (render.Mp4Writer)."""
    from dno.motion import skeleton as sk
    from render import Mp4Writer
    from render.playback import playback_scenes

    camera = _portrait(joints[frames[0]], turn_deg=60.0, margin=2.2)
    with Mp4Writer(path, fps) as video:
        for scene in playback_scenes(joints, frames, sk.PARENTS, figure, camera, style):
            video.append(hr.render(scene))
    print(f"wrote {path} ({len(frames)} frames at {fps} fps)")


def headless_ui(args: argparse.Namespace) -> int:
    """The editor's whole UI, rendered offscreen after an optional scripted demo, as a PNG."""
    from app.demo import screenshot
    from app.host import Host

    if args.screenshot is None:
        raise SystemExit("error: --headless --ui needs --screenshot OUT.png")
    if args.open is not None and not args.open.exists():
        raise SystemExit(f"error: {args.open} does not exist")
    host = Host.for_prior(args.prior, args.open, autosave=False, find_recoverable=False)
    host.start()
    try:
        out = screenshot(host, args.screenshot, args.size, args.demo)
    finally:
        host.close()
    print(f"wrote {out} (the editor, {args.size[0]}x{args.size[1]}, demo {args.demo})")
    return 0


MOTION_SUFFIXES = (".bvh", ".bvh.gz", ".npy", ".dno")


def editor_file(rest: list[str]) -> tuple[bool, Path | None]:
    """Whether the leftover arguments ask for the editor, and the file to open: none, or one motion/project."""
    if not rest:
        return True, None
    if len(rest) == 1 and not rest[0].startswith("-") and rest[0].lower().endswith(MOTION_SUFFIXES):
        return True, Path(rest[0])
    return False, None


def editor(path: Path | None, prior: Path | None, rest: list[str]) -> int:
    """Open the editor window; with no display, say so and run the headless job (sampling) instead."""
    from app.window import WindowUnavailable, display_available

    if path is not None and not path.exists():
        raise SystemExit(f"error: {path} does not exist")
    if display_available():
        from app.host import Host
        from app.window import run

        host = Host.for_prior(prior, path)
        host.start()
        try:
            return run(host)
        except WindowUnavailable as exc:
            host.close()
            reason = str(exc)
    else:
        reason = "no display (DISPLAY and WAYLAND_DISPLAY are unset)"
    print(f"DNO Studio: {reason}, so the editor window cannot open. Running the headless job instead: "
          "sampling motions from the prior (python -m dno.prior.sample) into out/samples/. For a picture of the "
          "editor without a display: python main.py --headless --ui --screenshot editor.png", file=sys.stderr)
    from dno.prior.sample import main as sample_main

    sample_main(rest if path is None else [])
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description="DNO Studio", epilog="`python main.py [FILE]` opens the editor; "
                                     "with --sample (or without a display) the remaining options go to "
                                     "`python -m dno.prior.sample`.")
    parser.add_argument("--headless", action="store_true", help="render without a window (EGL)")
    parser.add_argument("--open", type=Path, help="a motion: .bvh, .bvh.gz, joints .npy or features .npy")
    parser.add_argument("--frame", type=int, default=0, help="frame for --screenshot (negative counts from the end)")
    parser.add_argument("--frames", type=parse_frames, default=(None, None), help="A:B frame range for --video")
    parser.add_argument("--size", type=parse_size, default=(1280, 720), help="WIDTHxHEIGHT (default 1280x720)")
    parser.add_argument("--onion", type=int, default=0, help="onion skins on each side, 3 frames apart")
    parser.add_argument("--screenshot", type=Path, help="write one frame as PNG")
    parser.add_argument("--video", type=Path, help="write the frame range as MP4")
    parser.add_argument("--ui", action="store_true", help="with --headless: render the whole editor UI")
    parser.add_argument("--demo", choices=("none", "drag", "path", "obstacle"), default="none",
                        help="with --headless --ui: a scripted edit before the screenshot")
    parser.add_argument("--prior", type=Path, help="the prior file (default: assets/prior.pt)")
    parser.add_argument("--script", type=Path, help="with --headless: run a Python script on an editing session "
                        "(see editing.script); --open FILE starts it on that file, --screenshot renders the result")
    parser.add_argument("--sample", action="store_true", help="sample from the prior instead of opening the editor")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args, rest = build_parser().parse_known_args(argv)
    if args.headless:
        if rest:
            raise SystemExit(f"error: unknown options for --headless: {' '.join(rest)}")
        return headless_ui(args) if args.ui else headless(args)
    wants_editor, path = editor_file(rest)
    if wants_editor and not args.sample:
        return editor(path or args.open, args.prior, [])
    from dno.prior.sample import main as sample_main

    sample_main(rest)
    return 0


if __name__ == "__main__":
    sys.exit(main())
