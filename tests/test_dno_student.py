"""DNO through the one-call student in the benchmarks: `dno.evaluation.evaluate --student` runs its DNO
methods through the student (the baselines keep the chain), and bench.dno's student section
(bench.dno_student) times and converges through it. On the tiny prior with a tiny student (another
seed's tiny denoiser, saved as a distillation snapshot) and synthetic clips."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from bench import dno_student
from dno.evaluation import evaluate
from dno.motion.placement import HEADING_SIGMA, canonicalize
from dno.prior.prior import student_state
from tests import synth

F = 24


@pytest.fixture(scope="module")
def student_file(tmp_path_factory, tiny_prior_of):
    """A snapshot file holding a tiny student: the seed-1 tiny denoiser, called at step 999."""
    path = tmp_path_factory.mktemp("student") / "student_00001.pt"
    torch.save(student_state(tiny_prior_of(1).model, 999, half=False), path)
    return path


@pytest.fixture(scope="module")
def clips() -> np.ndarray:
    placed = [canonicalize(synth.motion(F, s), floor=False, sigma=HEADING_SIGMA) for s in (0, 1)]
    return np.stack(placed).astype(np.float32)


class Calls:
    """Forward calls of the student and of the teacher of a prior, counted by hooks."""

    def __init__(self, prior) -> None:
        self.student = self.teacher = 0
        self._hooks = [prior.student.register_forward_hook(lambda *a: self._count("student")),
                       prior.model.register_forward_hook(lambda *a: self._count("teacher"))]

    def _count(self, which: str) -> None:
        setattr(self, which, getattr(self, which) + 1)

    def take(self) -> tuple[int, int]:
        """(student, teacher) calls since the last take."""
        out = (self.student, self.teacher)
        self.student = self.teacher = 0
        return out

    def remove(self) -> None:
        for hook in self._hooks:
            hook.remove()


def test_evaluate_runs_its_dno_methods_through_the_student(tiny_prior, student_file, clips, tmp_path,
                                                           one_torch_thread):
    args = evaluate.parse(["--task", "refinement", "--data", str(tmp_path), "--json", str(tmp_path / "r.json"),
                           "--methods", "dno,dnofoot,dnogn,lgd,smooth", "--steps", "2", "--gn-iterations", "1",
                           "--lgd-iters", "1", "--student", str(student_file)])
    prior = replace(tiny_prior)  # the shared tiny prior stays without a student
    evaluate.prepare(prior, args)
    assert args.dno["student"] is True and args.student_timesteps == [999] and args.ddim_steps == 2
    problem = evaluate.build(prior, "refinement", clips, args, 0)
    calls = Calls(prior)
    try:
        for method in evaluate.DNO_METHODS:
            joints = evaluate.run_method(prior, method, problem, args)[method]
            student, teacher = calls.take()
            assert joints.shape == clips.shape and student >= 2 and teacher == 0, method
        evaluate.run_method(prior, "lgd", problem, args)
        assert calls.take()[0] == 0  # the baselines keep the DDIM chain
        rows = evaluate.run_method(prior, "refine", problem, args)  # tasks.refinement's own, through the student
        assert set(rows) == {"refine", "refine_dno"} and calls.take() == (2, 0)
        assert np.abs(rows["refine"] - rows["refine_dno"]).max() > 0  # the offsets
    finally:
        calls.remove()

    plain = evaluate.parse(["--task", "refinement", "--data", str(tmp_path), "--json", str(tmp_path / "p.json")])
    evaluate.prepare(replace(tiny_prior), plain)
    assert "student" not in plain.dno and plain.student is None
    with pytest.raises(ValueError, match="carries no student"):
        evaluate.prepare(replace(tiny_prior), evaluate.parse([*("--task", "refinement", "--data", str(tmp_path)),
                                                              *("--json", "x.json", "--student")]))


def test_bench_dno_student_section_times_and_converges_through_the_student(tiny_prior, student_file, clips,
                                                                           one_torch_thread):
    from dno.prior.student_option import use_student

    prior = replace(tiny_prior)
    assert use_student(prior, str(student_file), 500)
    assert prior.student_timesteps() == [999, 500]
    speed = dno_student.student_speed(prior, frames=F, warmup=0, iters=1)
    assert set(speed) == {"2_threads", "1_thread", "load_avg_1min_at_timing"}
    for row in (speed["2_threads"], speed["1_thread"]):
        assert set(row) == {"student", "ddim_4", "ddim_2", "ddim_4_over_student", "ddim_2_over_student"}
        assert row["ddim_4_over_student"] == pytest.approx(row["ddim_4"] / row["student"])
    assert torch.get_num_threads() == 1  # restored

    calls = Calls(prior)
    try:
        out = dno_student.student_converge(prior, clips, steps=2)
    finally:
        calls.remove()
    # per task (refinement, in-betweening, the default refinement: 2 steps, too few for its lead) 2 DNO steps
    # through the 4-step chain (4 teacher calls each) and 2 through the two-call student chain (1 student + 1
    # teacher call each)
    assert calls.take() == (3 * 2, 3 * (4 * 2 + 2))
    default = out["refinement_default"]
    assert default["error_ratio"] == pytest.approx(default["student"]["error_cm"] / default["ddim_4"]["error_cm"])
    for task in ("refinement", "inbetween"):
        row = out[task]
        assert {"student", "ddim_4", "error_ratio", "rule"} <= set(row)
        for side in (row["student"], row["ddim_4"]):
            assert side["of"] == 2 and side["error_cm"] > 0 and side["seconds"] > 0
        assert row["error_ratio"] == pytest.approx(row["student"]["error_cm"] / row["ddim_4"]["error_cm"])
