"""A task run for several seeds is one history entry whose alternatives are the seeds' results
(editing.history.Entry.alternatives, Session.choose), on the tiny prior."""

from __future__ import annotations

import numpy as np
import pytest

from editing import EditError
from editing.problems import decode, random_latent
from editing.worker import Gate

F = 16


def test_generate_for_three_seeds_is_one_entry_with_three_alternatives(tiny_session):
    s = tiny_session()
    s.generate(seed=1, frames=F)
    s.wait()
    s.generate(seed=5, frames=F, count=3)
    s.wait()
    snap = s.snapshot()
    assert snap.labels == ("generate motion (seed 1, 16 frames)", "generate motion (seed 7, 16 frames) (3 of 3)")
    assert snap.alternatives == tuple(f"generate motion (seed {k}, 16 frames) ({k - 4} of 3)" for k in (5, 6, 7))
    assert snap.chosen == 2 and snap.index == 1 and snap.can_undo and not snap.can_redo
    assert np.array_equal(s.history.current.z, random_latent(F, 7))
    s.choose(0)
    s.wait()
    snap = s.snapshot()
    assert snap.chosen == 0 and snap.index == 1 and len(snap.labels) == 2  # in place: no new undo step
    assert snap.labels[-1] == snap.alternatives[0] and s.history.current.seed == 5
    entry = s.history.current
    assert np.allclose(snap.motion.joints, decode(s.prior, entry.z, entry.settings).joints)
    s.undo()
    s.wait()
    assert s.snapshot().index == 0 and s.snapshot().alternatives == ()
    s.redo()
    s.wait()
    assert s.snapshot().chosen == 0 and np.array_equal(s.history.current.z, random_latent(F, 5))


def test_a_run_task_for_two_seeds_streams_seed_k_of_n_and_commits_once(tiny_session):
    s = tiny_session()
    s.generate(seed=1, frames=F)
    s.wait()
    seen = []
    s.add_listener(lambda e: seen.append(e.snapshot.seed_of) if e.kind == "step" else None)
    s.inbetween(seed=3, count=2)
    s.wait()
    assert (1, 2) in seen and (2, 2) in seen and s.snapshot().seed_of is None
    entries = s.history.entries
    assert len(entries) == 2 and [a.seed for a in entries[1].alternatives] == [3, 4]
    a, b = entries[1].alternatives
    assert a.label == "in-between (16 frames), seed 3 (1 of 2)" and not np.array_equal(a.z, b.z)
    assert a.info["reason"] and entries[1].chosen == 1 and [c.id for c in entries[1].constraints] == ["key@0", "key@15"]


def test_choosing_drops_the_redo_branch_built_on_the_other_alternative(tiny_session):
    s = tiny_session()
    s.generate(seed=1, frames=F, count=2)
    s.drag("right_wrist", 8, (0.3, 1.2, 0.2))
    s.wait()
    s.undo()
    s.wait()
    assert s.snapshot().can_redo
    s.choose(0)
    s.wait()
    assert not s.snapshot().can_redo and len(s.history.entries) == 1
    s.choose(5)
    with pytest.raises(EditError, match="no alternative 5"):
        s.wait()
    with pytest.raises(EditError, match="1 to 32 seeds"):
        s.refine(count=0)
        s.wait()


def test_cancelling_a_series_commits_none_of_its_seeds(tiny_session):
    s = tiny_session(Gate())
    s.generate(seed=1, frames=F)
    tiny_session.allow(s, 1)
    s.refine(seed=2, count=3)
    tiny_session.allow(s, 1 + 2 * tiny_session.RUN_STEPS)  # the command, then into the second seed
    assert s.snapshot().seed_of[1] == 3
    s.cancel()
    tiny_session.allow(s, 100)
    assert len(s.history.entries) == 1 and not s.snapshot().busy
