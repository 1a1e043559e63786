"""Progress bars for long library calls: off unless the application asks for them.

A long computation (the tempering of :func:`kincal.particles.smc.smc_sampler`) asks
:func:`current_progress` for a callback; by default there is none.  An application wraps the
call in :func:`report_progress` with a factory (:func:`tqdm_progress` draws tqdm bars on stderr,
as the ``kincal`` command does unless ``-q``).  The setting is a :class:`contextvars.ContextVar`:
it holds for the calling thread only, and worker processes never see it.
"""

from __future__ import annotations

import sys
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Callable

#: ``task -> callback or None``: the active progress factory (None: no progress anywhere).
_FACTORY: ContextVar[Callable | None] = ContextVar("kincal_progress", default=None)

__all__ = ["current_progress", "report_progress", "tqdm_progress"]


@contextmanager
def report_progress(factory: Callable[[str], Callable | None] | None):
    """Within the block, long calls report through ``factory(task) -> callback or None`` (None: silence)."""
    token = _FACTORY.set(factory)
    try:
        yield
    finally:
        _FACTORY.reset(token)


def current_progress(task: str) -> Callable | None:
    """The progress callback for a long call starting now, or None (the default).

    ``task`` is what starts: ``"smc"``, whose callback ``(step, temperature)`` is called after each
    tempering step (temperature λ in [0, 1]; 1 is the end).
    """
    factory = _FACTORY.get()
    return None if factory is None else factory(task)


def tqdm_progress(*, file=None, disable: bool | None = None) -> Callable[[str], Callable]:
    """A :func:`report_progress` factory drawing tqdm bars on ``file`` (default stderr).

    ``disable``: True, no bar; None (default), no bar unless ``file`` is a terminal (tqdm's rule).
    """
    def factory(task: str):
        if task != "smc":
            return None
        from tqdm import tqdm  # only when a bar is drawn

        bar = tqdm(total=1.0, desc="smc tempering", file=sys.stderr if file is None else file, disable=disable,
                   bar_format="{desc}: {percentage:3.0f}%|{bar}| λ = {n:.3g} [{elapsed}{postfix}]",
                   dynamic_ncols=True)

        def update(step: int, temperature: float) -> None:
            bar.n = float(temperature)
            bar.set_postfix_str(f"step {step}", refresh=True)
            if temperature >= 1.0:
                bar.close()

        return update

    return factory
