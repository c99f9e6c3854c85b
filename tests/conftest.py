"""Shared test set-up: GL chosen before any test imports mujoco; torch kept to one thread."""

import os

import pytest
import torch

os.environ.setdefault("LP_NUM_THREADS", "1")
# One intra-op thread for every test: on the 2-core VM two are far slower on small ops
# (docs/PERFORMANCE.md), and results then do not depend on the thread count.
torch.set_num_threads(1)

try:
    from eventsim.gl import check_gl

    check_gl()
    GL_AVAILABLE, GL_REASON = True, ""
except Exception as exc:  # any failure means: skip the render tests, say why
    GL_AVAILABLE, GL_REASON = False, str(exc)

needs_gl = pytest.mark.skipif(not GL_AVAILABLE, reason=f"no off-screen GL: {GL_REASON}")
