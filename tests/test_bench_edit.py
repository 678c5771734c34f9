"""bench.edit times the step its document edits with: through the student's chain when the document uses it."""

from bench.edit import step_config
from editing import EditConfig, Settings


def test_the_timed_step_follows_the_documents_chain_and_optimiser():
    chain = step_config(Settings(ddim_steps=3, edit=EditConfig(lr=0.2)))
    assert (chain.student, chain.ddim_steps, chain.lr, chain.warmup, chain.cosine) == (False, 3, 0.2, 0, False)
    assert step_config(Settings(student=True)).student is True
