"""The `--student [PATH]` and `--student-refine-t T` options of the entry points that can decode
through a prior's distilled student (`dno.prior.distill`, `dno.prior.progressive`): bench.prior, bench.dno, bench.edit,
bench.import_fit, dno.evaluation.evaluate."""

from __future__ import annotations

import argparse

from dno.prior.prior import Prior


def add_student_options(ap: argparse.ArgumentParser, what: str) -> None:
    """Add --student [PATH] (None: off; "": the prior file's own student) and --student-refine-t T;
    `what` says what goes through the student (e.g. "score the samples")."""
    ap.add_argument("--student", nargs="?", const="", default=None, metavar="PATH",
                    help=f"{what} through the distilled student's chain (dno.prior.distill or .progressive): the "
                         "prior file's own, or PATH's (a distillation snapshot student_*.pt, a run's last.pt, a "
                         "progressive distillation's stage_K.pt, or a prior file carrying one)")
    ap.add_argument("--student-refine-t", type=int, default=None, metavar="T",
                    help="with --student: the teacher's second call at step T after the student's "
                         "(Prior.student_refine_t; 0: one call; default: the file's own)")
    ap.add_argument("--student-encoder", default=None, metavar="PATH",
                    help="with --student: the student's encoder (dno.prior.encoder: a shipped file or a run's "
                         "last.pt; 'none': no encoder; default: the shipped one when it is the shipped student's)")


def use_student(prior: Prior, path: str | None, refine_t: int | None, ckpt: object = None,
                encoder: str | None = None) -> bool:
    """Put the student of `path` on the prior (in place; "" keeps the prior file's own) with the refine
    step refine_t (None: the file's own) and the encoder of `encoder` ("none": none; None: the prior's own,
    if it encodes for that student); whether the student is on (path not None). ckpt names the prior file in
    the error raised when it is asked for and there is none."""
    if path is None:
        return False
    if path:
        from dno.prior.distill import attach_student

        attach_student(prior, path, refine_t)
    if prior.student is None:
        raise ValueError(f"{ckpt or 'assets/prior.pt'} carries no student; pass --student PATH "
                         "(e.g. assets/student.pt)")
    if refine_t is not None:
        prior.student_refine_t = refine_t
    if encoder == "none":
        prior.student_encoder = None
    elif encoder is not None:
        from dno.prior.encoder import attach_encoder

        attach_encoder(prior, encoder)
    return True
