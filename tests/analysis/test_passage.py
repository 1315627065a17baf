"""analyse_passage on synthetic passages: the pieces agree with their closed forms."""

import numpy as np
import pytest

from app.analysis.passage import PassageAnalysis, analyse_passage
from tests.synthetic import F1_HZ, PAPER_TRUCK_AXLE_SPACINGS_M, synthetic_passage


def test_paper_truck_passage():
    passage = synthetic_passage(22.4, noise_microstrain=0.2, seed=4)
    result = analyse_passage(
        passage.total_microstrain.astype(np.float32), 1000.0, F1_HZ, 22.4, 0.3, PAPER_TRUCK_AXLE_SPACINGS_M
    )
    assert isinstance(result, PassageAnalysis)
    assert result.filter_span_samples == 235
    assert result.velocity_bin == 74  # 22.4 / 0.3 = 74.67
    assert result.vehicle_class == "1+1+3"
    assert result.daf.shape == (15,) and np.isfinite(result.daf).all()
    # The estimate against the exact static part: section 3 says the MAF overestimates DAF a
    # little at highway speeds; with a 10 % dynamic part every DAF lies within 0.9 .. 1.3, and
    # within 0.1 of the exact ratio.
    exact = passage.total_microstrain.max(axis=1) / passage.static_microstrain.max(axis=1)
    assert np.all((result.daf > 0.9) & (result.daf < 1.3))
    np.testing.assert_allclose(result.daf, exact, atol=0.1)


def test_oscillation_free_single_axle_daf_is_the_filter_flattening_in_closed_form():
    # One 100 kN axle at 4 m/s, no dynamic part: the midspan static strain is a symmetric
    # triangle in time, peak S at t = 10 m / 4 m/s = 2.5 s (sample 2500), slope S / 2.5 s on both
    # sides. The centred average over 235 samples (h = 117) at the peak is
    # S (1 - 2 * sum_{k=1..h} k / (2500 * 235)) = S (1 - h (h + 1) / (2500 * 235)), so
    # DAF_B = 1 / (1 - 117 * 118 / 587500). Off midspan the triangle is lopsided and the average
    # peaks off-centre, higher: 1 <= DAF_A, DAF_C <= DAF_B.
    passage = synthetic_passage(4.0, axle_weights_kn=[100.0], axle_spacings_m=[], dynamic_fraction=0.0)
    result = analyse_passage(passage.total_microstrain, 1000.0, F1_HZ, 4.0, 0.3, [])
    assert result.vehicle_class == "1"
    expected_b = 1.0 / (1.0 - 117 * 118 / 587500)
    np.testing.assert_allclose(result.daf[5:10], expected_b, rtol=1e-9)
    assert np.all(result.daf >= 1.0)
    assert np.all(result.daf[[0, 1, 2, 3, 4, 10, 11, 12, 13, 14]] <= expected_b + 1e-12)


@pytest.mark.parametrize(
    "strain",
    [np.zeros(100), np.zeros((3, 0)), np.full((2, 10), np.nan), np.array([[0.0, np.inf]])],
)
def test_rejects_bad_records(strain):
    with pytest.raises(ValueError):
        analyse_passage(strain, 1000.0, F1_HZ, 20.0, 0.3, [])


def test_rejects_non_positive_speed():
    with pytest.raises(ValueError):
        analyse_passage(np.ones((1, 10)), 1000.0, F1_HZ, 0.0, 0.3, [])


def test_a_stuck_gauge_has_no_daf_with_or_without_the_pre_filter():
    # The filter leaves ~1e-12 of rounding noise on a constant row: judged on the filtered
    # record it would pass as a response of DAF 1.0 and enter baselines and windows.
    passage = synthetic_passage(22.4, noise_microstrain=0.2, seed=4)
    strain = passage.total_microstrain.copy()
    strain[3] = 123.456
    from app.analysis.daf import REASON_CONSTANT

    for cutoff_hz in (None, 10.0):
        result = analyse_passage(
            strain, 1000.0, F1_HZ, 22.4, 0.3, PAPER_TRUCK_AXLE_SPACINGS_M, prefilter_cutoff_hz=cutoff_hz
        )
        assert np.isnan(result.daf[3]), cutoff_hz
        assert result.no_daf_reasons[3] == REASON_CONSTANT
        others = np.delete(result.daf, 3)
        assert np.isfinite(others).all() and result.no_daf_reasons.count(None) == 14


def test_a_cut_off_at_or_below_f1_is_refused_by_the_analysis():
    # A bridge that estimated its f1 after its cut-off was set: registration could not check.
    passage = synthetic_passage(22.4, noise_microstrain=0.2, seed=4)
    with pytest.raises(ValueError, match="not above its f1"):
        analyse_passage(
            passage.total_microstrain,
            1000.0,
            F1_HZ,
            22.4,
            0.3,
            PAPER_TRUCK_AXLE_SPACINGS_M,
            prefilter_cutoff_hz=F1_HZ,
        )


def test_the_filter_design_cache_stays_bounded():
    from app.analysis import prefilter

    for k in range(prefilter._MAX_DESIGNS + 40):
        prefilter._design(10.0, 1000.0 + k * 0.01, 4)
    assert 0 < len(prefilter._SOS_CACHE) <= prefilter._MAX_DESIGNS
