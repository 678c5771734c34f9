"""Property test: random edit / pin / remove / toggle / undo / redo / cancel / worker-progress sequences
(10 x 100 = 1,000 operations) leave the session in exactly the state a sequential model predicts.

The model is a plain re-statement of the session's rules (editing.document): an edit on the running
edit's handle retargets it with a fresh step budget, anything else commits the running edit first;
pins and removals are recorded without a run; cancel drops the queue and the running edit. A Gate
lets the worker do exactly n units of work (a command or a DNO step) at a time, so the test also
covers commands that arrive while a run is half done. After every operation the history (labels,
constraints, index) must match, entries the model says share a latent must hold the same bits, and
the current motion must equal, bit for bit, the motion published when its entry was committed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from editing.worker import Gate

JOINTS = ("right_wrist", "left_foot")
FRAMES = (2, 9)
IDS = tuple(f"drag:{j}@{f}" for j in JOINTS for f in FRAMES) + tuple(f"pin:{j}@{f}-{f}" for j in JOINTS for f in FRAMES)

Cons = tuple[tuple[str, bool, tuple | None], ...]  # (id, enabled, drag target) per constraint


@dataclass
class ModelEntry:
    kind: str  # the first word of the entry's label
    cons: Cons
    token: int  # entries with the same token hold the same latent


@dataclass
class Model:
    steps: int  # the session's run length per target (tiny_session.RUN_STEPS)
    entries: list[ModelEntry] = field(default_factory=lambda: [ModelEntry("generate", (), 0)])
    index: int = 0
    queue: list[tuple] = field(default_factory=list)
    active: dict | None = None
    errors: int = 0
    tokens: int = 0

    # --- commands ------------------------------------------------------------------------------

    def _pending(self) -> Cons:
        return self.active["cons"] if self.active else self.entries[self.index].cons

    def _commit(self, kind: str, cons: Cons, token: int | None = None) -> None:
        if token is None:
            self.tokens += 1
            token = self.tokens
        del self.entries[self.index + 1 :]
        self.entries.append(ModelEntry(kind, cons, token))
        self.index = len(self.entries) - 1

    def _settle(self) -> None:
        if self.active:
            a, self.active = self.active, None
            self._commit(a["kind"], a["cons"])

    @staticmethod
    def _upsert(cons: Cons, c) -> Cons:
        return tuple(c if x[0] == c[0] else x for x in cons) if c[0] in [x[0] for x in cons] else cons + (c,)

    def _execute(self, op: tuple) -> None:
        name, *args = op
        current = lambda: self.entries[self.index]  # noqa: E731
        if name == "drag":
            key, to = args
            if self.active and self.active["key"] == key:
                cons = self._upsert(self.active["cons"], (key, True, to))
                self.active.update(cons=cons, left=self.steps, kind="drag")
                return
            self._settle()
            self.active = {"key": key, "kind": "drag", "left": self.steps,
                           "cons": self._upsert(current().cons, (key, True, to))}
        elif name == "pin":
            self._settle()
            self._commit("pin", self._upsert(current().cons, (args[0], True, None)), current().token)
        elif name in ("remove", "toggle"):
            cid = args[0]
            if cid not in [c[0] for c in self._pending()]:
                self.errors += 1
                return
            self._settle()
            if name == "remove":
                self._commit("remove", tuple(c for c in current().cons if c[0] != cid), current().token)
                return
            (c,) = [c for c in current().cons if c[0] == cid]
            cons = tuple((x[0], not x[1], x[2]) if x[0] == cid else x for x in current().cons)
            if c[1]:
                self._commit("disable", cons, current().token)
            else:
                self.active = {"key": cid, "kind": "enable", "left": self.steps, "cons": cons}
        elif name == "undo":
            self._settle()
            self.index = max(0, self.index - 1)
        elif name == "redo":
            self._settle()
            self.index = min(len(self.entries) - 1, self.index + 1)

    # --- the worker ----------------------------------------------------------------------------

    def unit(self) -> bool:
        if self.queue:
            self._execute(self.queue.pop(0))
        elif self.active:
            self.active["left"] -= 1
            if self.active["left"] == 0:
                self._settle()
        else:
            return False
        return True

    def allow(self, n: int) -> None:
        for _ in range(n):
            if not self.unit():
                return

    def cancel(self) -> None:
        self.queue, self.active = [], None


_DRAG = st.tuples(st.just("drag"), st.sampled_from(JOINTS), st.sampled_from(FRAMES),
                 st.tuples(*[st.sampled_from((-0.2, 0.1, 0.4))] * 3))
_ALLOW = st.tuples(st.just("allow"), st.integers(0, 12))  # up to four 3-step runs' units
_REDRAG = st.tuples(st.just("redrag"), st.tuples(*[st.sampled_from((-0.1, 0.2, 0.3))] * 3))  # the mouse moves on
OPS = st.one_of(  # drags and worker progress twice as likely as the rest
    _DRAG, _DRAG, _REDRAG, _ALLOW, _ALLOW,
    st.tuples(st.just("pin"), st.sampled_from(JOINTS), st.sampled_from(FRAMES)),
    st.tuples(st.sampled_from(("remove", "toggle")), st.sampled_from(IDS)),
    st.tuples(st.sampled_from(("undo", "redo", "undo", "redo", "cancel"))),
)


def apply(s, model: Model, op: tuple, last: list) -> None:
    name, *args = op
    if name == "redrag":  # the same handle as the last drag, a new target
        name, args = "drag", [*last[0], args[0]]
    if name == "drag":
        joint, frame, to = args
        last[0] = (joint, frame)
        key = s.drag(joint, frame, to)
        model.queue.append(("drag", key, to))
    elif name == "pin":
        joint, frame = args
        model.queue.append(("pin", s.pin(joint, (frame, frame))))
    elif name == "remove":
        s.remove_constraint(args[0])
        model.queue.append(op)
    elif name == "toggle":
        s.toggle_constraint(args[0])
        model.queue.append(op)
    elif name in ("undo", "redo"):
        getattr(s, name)()
        model.queue.append(op)
    elif name == "cancel":
        s.cancel()
        model.cancel()
    else:
        s.gate.allow(args[0], s._worker.idle)
        model.allow(args[0])


def check(s, model: Model, shown: dict, errors: list) -> None:
    """The worker is parked: compare the whole history with the model's."""
    h = s.history
    # a drag beyond the arm's reach is stored at the reach limit (editing.drags.within_reach; its values are
    # tested in test_reach / test_drag_local), and later entries carry it: the model, which knows only
    # the asked targets, checks which drags exist, their order and states, and that stored targets are finite
    real = [(e.label.split()[0], tuple((c.id, c.enabled, None) for c in e.constraints)) for e in h.entries]
    expected = [(m.kind, tuple((cid, on, None) for cid, on, _ in m.cons)) for m in model.entries]
    assert all(np.isfinite(c.get("to")).all() for e in h.entries for c in e.constraints if c.kind == "drag")
    assert real == expected and h.index == model.index, errors
    assert len(errors) == model.errors, errors
    first = {}
    for e, m in zip(h.entries, model.entries, strict=True):
        assert np.array_equal(first.setdefault(m.token, e.z), e.z)
    assert np.array_equal(s.snapshot().motion.joints, shown[h.current.serial])


# tiny_session is a factory: each example makes (and closes) its own session
@settings(max_examples=10, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(st.lists(OPS, min_size=100, max_size=100))
def test_random_operations_match_the_sequential_model(tiny_session, ops):
    s = tiny_session(Gate())
    shown, errors = {}, []

    def listen(e) -> None:
        if e.kind == "commit":
            shown[e.snapshot.serial] = e.snapshot.motion.joints
        elif e.kind == "error":
            errors.append(e.message)

    s.add_listener(listen)
    s.generate(seed=0, frames=12)
    tiny_session.allow(s, 1)
    model, last = Model(steps=tiny_session.RUN_STEPS), [(JOINTS[0], FRAMES[0])]
    try:
        for op in ops:
            apply(s, model, op, last)
            check(s, model, shown, errors)
        tiny_session.allow(s, 10**6)
        model.allow(10**6)
        check(s, model, shown, errors)
        assert not s.snapshot().busy and model.active is None and not model.queue
    finally:
        s.close()
