"""bench.takes runs: its session measurements (bench.take_drags) on a short take built from Bandai, on the
tiny prior, give the issue's keys with the values that are exact whatever the machine's speed."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.take_drags import measure_long, measure_open
from bench.take_files import join_takes, resample_take
from bench.takes import summary
from dno.motion.take import read_take, write_take

BANDAI = Path(__file__).resolve().parents[2] / "shared" / "mocap" / "bandai"


@pytest.fixture(scope="module")
def take_60fps(tmp_path_factory) -> Path:
    """14 s of joined Bandai walks resampled to 60 fps, as bench.takes builds its takes."""
    files = sorted(BANDAI.glob("dataset-2_walk_normal_*.bvh.gz"))
    if not files:
        pytest.skip(f"no Bandai takes in {BANDAI}")
    path = tmp_path_factory.mktemp("bench_takes") / "take_14s_60fps.bvh"
    write_take(path, resample_take(join_takes(files, 14.0), 60.0))
    return path


def test_the_take_builders_join_and_resample_to_the_length_and_rate_asked(take_60fps) -> None:
    take = read_take(take_60fps)
    assert take.fps == pytest.approx(60.0, rel=1e-6) and take.duration_s == pytest.approx(14.0, abs=1 / 60)


def test_the_session_measurements_give_every_key_and_leave_far_frames_exact(take_60fps, tiny_prior_file,
                                                                            tmp_path) -> None:
    opened = measure_open(str(take_60fps), str(tmp_path), str(tiny_prior_file))
    assert opened["native_frames"] == read_take(take_60fps).num_frames and opened["fps"] == 60.0
    assert opened["roundtrip_reader_mm"] < 0.1 and opened["open_s"] > 0
    long = measure_long(str(take_60fps), str(tmp_path), 1, str(tiny_prior_file))
    assert len(long["fresh_edit_s"]) >= 1 and long["drag"]["count"] + len(long["fresh_edit_s"]) == 3
    assert long["windows_fitted"] >= 1 and long["unchanged_max_m"] == 0.0 and long["unchanged_file_rows_max"] == 0.0
    assert long["drag"]["objective_cm"] < 5.0 and long["edit_in_source_rig_cm"] < 5.0  # the IK puts the wrist there
    keys = summary(opened, long, None, None)
    assert set(keys) == {"open_s", "first_edit_s", "drag", "unchanged_max_m", "seam_jerk_ratio", "roundtrip_mm",
                         "edit_in_source_rig_cm", "export_s", "peak_rss_mb", "blender_edit"}
    assert keys["roundtrip_mm"]["blender"] is None and keys["blender_edit"] is None
