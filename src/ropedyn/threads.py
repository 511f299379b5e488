"""torch CPU threads for the work a command does in its own process.

`ropedyn train`, `evaluate`, `predict` and `plan` each take --threads (default
`config.DEFAULT_THREADS`, 1); `demo` and `reproduce` run evaluation and planning in their own
process too, so they set the same count for those stages with `torch_threads`. On a 2-core
machine two threads made a tiny reproduction's planning ten times slower while another
process held a core (docs/reliability.md, "Threads on a busy machine")."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator


@contextlib.contextmanager
def torch_threads(threads: int) -> Iterator[None]:
    """Run the block with `threads` torch CPU threads (0: leave torch's count as it is), and
    restore the count it had afterwards. A negative count is a ValueError."""
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 0:
        raise ValueError(f"threads must be an integer >= 0 (0: torch's default), got {threads!r}")
    import torch

    before = torch.get_num_threads()
    if threads > 0:
        torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)
