"""Run inside Blender (headless): import BVH files with Blender's own importer, report bone heads;
or re-export a BVH through Blender's exporter. Used by bench.takes and tests/test_take_blender.py.

    blender -b --factory-startup --python bench/blender_bvh.py -- heads OUT.json IN.bvh [IN2.bvh ...]
    blender -b --factory-startup --python bench/blender_bvh.py -- export IN.bvh OUT.bvh [IN2.bvh OUT2.bvh ...]

heads: for each file, every pose bone's head in world space (Blender units, the importer's Y-up →
Z-up conversion applied) on every frame: {"files": [{"names": [...], "heads": [[[x, y, z], ...], ...]}]}.
export: each IN imported (the scene taking its frame rate and range) and written by Blender's own BVH
exporter to its OUT (Blender's Z-up world, the file's units).
Debian's Blender 3.4 importer opens files with mode 'rU', which Python 3.11 refuses, so `open` is
patched in io_anim_bvh.import_bvh before the importer runs.
"""

import builtins
import json
import sys

import bpy  # noqa: F401 (Blender's own module; this file runs only inside Blender)
import io_anim_bvh.import_bvh as import_bvh


def _open_without_u(file, mode="r", *args, **kwargs):
    return builtins.open(file, mode.replace("U", ""), *args, **kwargs)


import_bvh.open = _open_without_u


def _import(path):
    bpy.ops.object.select_all(action="DESELECT")
    bpy.ops.import_anim.bvh(filepath=path, frame_start=1, use_fps_scale=False, update_scene_fps=True,
                            update_scene_duration=True, rotate_mode="NATIVE")
    return bpy.context.view_layer.objects.active


def heads(out, paths):
    scene = bpy.context.scene
    files = []
    for path in paths:
        arm = _import(path)
        action = arm.animation_data.action
        first, last = (int(round(v)) for v in action.frame_range)
        frames = []
        for f in range(first, last + 1):
            scene.frame_set(f)
            frames.append([list(arm.matrix_world @ pb.head) for pb in arm.pose.bones])
        files.append({"path": path, "names": [pb.name for pb in arm.pose.bones], "heads": frames})
    with open(out, "w") as fh:
        json.dump({"files": files}, fh)


def export(src, dst):
    arm = _import(src)
    action = arm.animation_data.action
    first, last = (int(round(v)) for v in action.frame_range)
    bpy.ops.export_anim.bvh(filepath=dst, frame_start=first, frame_end=last, root_transform_only=False)


def main():
    args = sys.argv[sys.argv.index("--") + 1:]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if args[0] == "heads":
        heads(args[1], args[2:])
    elif args[0] == "export" and len(args) >= 3 and len(args) % 2 == 1:
        for src, dst in zip(args[1::2], args[2::2], strict=True):
            export(src, dst)
    else:
        raise SystemExit(f"cannot run {args!r}: give heads OUT.json IN.bvh ... | export IN.bvh OUT.bvh [IN2 OUT2 ...]")


main()
