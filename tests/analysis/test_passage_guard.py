"""A record shorter than one natural period is refused, not padded without bound."""

from __future__ import annotations

import numpy as np
import pytest

from app.analysis.passage import analyse_passage


def test_record_shorter_than_the_filter_span_is_refused() -> None:
    # 100 kHz sampling on a 0.1 Hz bridge: a span of 1,000,001 samples for 20 samples.
    strain = np.ones((64, 20), dtype=np.float32)
    with pytest.raises(ValueError, match="shorter than the filter span of 1000001 samples"):
        analyse_passage(strain, 100_000.0, 0.1, 20.0, 0.3, [3.0])


def test_record_of_exactly_one_span_is_analysed() -> None:
    strain = np.tile(np.sin(np.linspace(0, np.pi, 235)), (3, 1))
    result = analyse_passage(strain, 1000.0, 4.24, 20.0, 0.3, [3.6, 6.1, 1.3, 1.3])
    assert result.filter_span_samples == 235 and result.daf.shape == (3,)
