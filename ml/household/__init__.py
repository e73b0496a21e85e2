"""The bundled household domain (shared/spec/household-domain.md): AOG files, simulator,
oracle annotator, synthetic scenes and the benchmark splits."""

from __future__ import annotations

import functools
from pathlib import Path

from ml.domain.domain import Domain, load_domain

DOMAIN_DIR = Path(__file__).parent


@functools.cache
def load_household() -> Domain:
    """The household domain, parsed once per process (it is immutable)."""
    return load_domain(DOMAIN_DIR)
