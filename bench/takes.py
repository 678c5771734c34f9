"""Takes benchmark (issue 17): open, edit and export long takes on their own rigs through `editing.Session`,
and Blender's importer on the exports.

    python -m bench.takes --data DIR --json OUT [--minutes 10] [--drags 6] [--prior FILE]
                          [--source TAKE] [--blender PATH | --no-blender]

DIR is the shared mocap folder (DIR/bandai, DIR/cmu) or the Bandai folder. Test takes are built from
Bandai with the project's own writer in a temporary folder (bench.take_files: takes joined end to end,
resampled from 30 to 120 fps): a 30 s and a `--minutes` long take. The source-rig take (--source) is
the longest CMU iClone take (60 fps, `CC_Base_*` joints, fingers). Each take is measured in a fresh
process through the session's public API as a script drives it (bench.take_drags); times run from
the call to the moment the session says it is done (`wait()` returned), on the default prior
(loaded before the clock starts: `prior_load_s`) with the session's default settings.

Keys:
- open_s: the 30 s 120 fps take, `Session.open(path)` called → `wait()` returned (ready to edit; no fit);
- first_edit_s: on the long take, the first drag (right wrist 5-15 cm, a region not yet fitted):
  `grab` (mouse-down) called → `drag` → `release` → `wait()` returned, i.e. the window fitted and the
  drag committed; fresh_edit_s lists every drag that fitted a new window;
- drag {median_s, p95_s, objective_cm, max_cm, count}: the long take, drags in windows already fitted
  (the right wrist again at the same frame to a new target, then the left wrist 0.2 s later; at
  --drags random places), timed as first_edit_s (a script releases at once, so these commit the kinematic
  drag with the prior's steps that ran before the release); long.drag_held {median_s, max_s}: the left
  wrist once more at each place with the mouse held still (no release) until the run ends by itself
  (its tolerance, steps, or settle_s after the target): the prior's own run. objective_cm is the median
  distance of the dragged
  joint from its target at the frame it was dragged at, on the committed motion the session shows right
  after that drag (max_cm the largest), over all drags. long.held_in_session_cm: the same at the end, for
  every drag's last target (later drags may move earlier ones); long.drags_met_at_another_frame: drags
  whose constraint the session holds at another frame (a take's drags are met on the prior's 20 fps grid);
- unchanged_max_m: the largest change of any t2m joint, shown at the file's rate, on the native frames
  no touched window reaches (must be 0); unchanged_file_rows_max: the same frames' channel values in
  the exported file against the source's (file units);
- seam_jerk_ratio: mean jerk of the edited 20 fps joints on the touched windows' blend ramps over that
  on the rest of those windows;
- roundtrip_mm {reader, blender}: a take exported unedited (`export_bvh` onto its own rig): the
  largest distance of any joint on any frame from the source's, through our reader (the 30 s take and
  the source-rig take: the larger) and through Blender's importer (the source-rig take, every bone);
- edit_in_source_rig_cm: the long take's export read back by our reader: the largest distance of a
  dragged joint from its drag's last target at the frame it was dragged at (long.export_vs_session_cm:
  from the joint the session shows there);
- export_s: the long take, `export_bvh` called → `wait()` returned (the file written);
- peak_rss_mb: the long take's process (VmHWM after its export, before the checks read the file back);
- blender_edit {outside_max_mm, objective_cm, ...}: the source-rig take, its right wrist dragged 11 cm
  at its middle frame, exported; Blender imports the source and the export: the largest bone-head
  difference on the frames outside the edit's windows (0 to the file's precision), and the dragged
  bone's head from its target at the dragged frame (bench.take_blender). null without Blender.
Details per take under take_30s, long, source_rig; the machine's load before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from bench.take_blender import check_edit_in_blender, find_blender
from bench.take_drags import measure_long, measure_open, measure_source_rig
from bench.take_files import bandai_files, in_fresh_process, join_takes, resample_take, source_rig_take
from dno.motion.take import write_take

RIG_DRAG_M = (0.08, 0.06, 0.05)  # the source-rig take's drag of the right wrist (11 cm)
TAKE_FPS = 120.0


def build_takes(files: list[Path], out_dir: Path, minutes: float) -> tuple[Path, Path]:
    """(30 s, `minutes` long) takes at TAKE_FPS joined from Bandai's `files`, written to out_dir."""
    short, long = out_dir / "take_30s_120fps.bvh", out_dir / f"take_{minutes:g}min_120fps.bvh"
    write_take(short, resample_take(join_takes(files, 30.0), TAKE_FPS))
    write_take(long, resample_take(join_takes(files, minutes * 60.0), TAKE_FPS))
    return short, long


def load() -> list[str]:
    return Path("/proc/loadavg").read_text().split()[:3] if Path("/proc/loadavg").exists() else []


def summary(opened: dict, long: dict, rig: dict | None, blender: dict | None) -> dict:
    """The issue's keys from the per-take figures."""
    readers = [opened["roundtrip_reader_mm"]] + ([rig["roundtrip_reader_mm"]] if rig else [])
    edit = None if blender is None else {k: blender[k] for k in ("outside_max_mm", "objective_cm", "changed_max_mm",
                                                                 "outside_frames", "frames", "bones")}
    return {"open_s": opened["open_s"], "first_edit_s": long["first_edit_s"], "drag": long["drag"],
            "unchanged_max_m": long["unchanged_max_m"], "seam_jerk_ratio": long["seam_jerk_ratio"],
            "roundtrip_mm": {"reader": max(readers), "blender": blender["roundtrip_mm"] if blender else None},
            "edit_in_source_rig_cm": long["edit_in_source_rig_cm"], "export_s": long["export_s"],
            "peak_rss_mb": long["peak_rss_mb"], "blender_edit": edit}


def run(args: argparse.Namespace) -> dict:
    files = bandai_files(args.data)
    source = args.source or source_rig_take(args.data)
    blender = None if args.no_blender else find_blender(args.blender)
    prior = str(args.prior) if args.prior else None
    results: dict = {"load_before": load()}
    with tempfile.TemporaryDirectory(prefix="bench_takes_") as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        short, long_take = build_takes(files, tmp, args.minutes)
        results["build_s"] = round(time.perf_counter() - t0, 1)
        opened = in_fresh_process(measure_open, str(short), str(tmp), prior)
        long = in_fresh_process(measure_long, str(long_take), str(tmp), args.drags, prior)
        rig = in_fresh_process(measure_source_rig, str(source), str(tmp), prior, RIG_DRAG_M) if source else None
        checked = None
        if rig is not None and blender is not None:
            checked = check_edit_in_blender(blender, *(Path(p) for p in rig["files"]), rig.pop("edit"), tmp)
        elif rig is not None:
            rig.pop("edit")
    results.update(summary(opened, long, rig, checked))
    results.update({"take_30s": opened, "long": long, "source_rig": rig, "blender": checked,
                    "blender_exe": blender, "load_after": load(), "cpus": os.cpu_count()})
    return results


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, required=True,
                    help="the mocap folder (with bandai/, cmu/) or the Bandai folder")
    ap.add_argument("--json", type=Path, required=True)
    ap.add_argument("--minutes", "--long-minutes", type=float, default=10.0, help="length of the long take")
    ap.add_argument("--drags", type=int, default=6, help="places dragged on the long take (3 drags each)")
    ap.add_argument("--prior", type=Path, default=None, help="prior checkpoint (default: the shipped one)")
    ap.add_argument("--source", type=Path, default=None, help="source-rig take (default: the longest CMU take)")
    ap.add_argument("--blender", default=None, help="Blender executable (default: blender on PATH)")
    ap.add_argument("--no-blender", action="store_true")
    args = ap.parse_args()
    results = run(args)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(results, indent=1))
    print(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
