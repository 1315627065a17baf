"""Crack damage: the stiffness-loss field, and Table 2 of the paper."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from simulator.bridge.damage import Damage, stiffness_factor, table2_damages
from simulator.bridge.plate import PlateModel

TABLE2_CSV = Path("/work/shared/paper/table2_frequencies.csv")
# Table 2 as printed (kept here so the test does not depend on a file outside the repo).
PAPER_TABLE2 = {
    ("full_through", 0.1): (4.18, -1.41),
    ("part_through_1", 0.1): (4.21, -0.70),
    ("part_through_2", 0.1): (4.21, -0.70),
    ("full_through", 0.3): (4.018, -5.23),
    ("part_through_1", 0.3): (4.14, -2.35),
    ("part_through_2", 0.3): (4.14, -2.35),
}
# Largest gap we accept between our relative f1 change and the paper's, in
# percentage points. The model is within 0.04 points everywhere except 30 %
# part-through (0.11 points: our part-through/full-through ratio is 0.47, the
# paper's 0.45).
TOLERANCE_POINTS = 0.12


@pytest.fixture(scope="module")
def healthy_f1_hz() -> float:
    return float(PlateModel().modes(1).frequencies_hz[0])


def _f1_hz(damage: Damage) -> float:
    return float(PlateModel(damage=damage).modes(1).frequencies_hz[0])


def test_paper_table_in_the_test_matches_the_shared_csv() -> None:
    if not TABLE2_CSV.exists():
        pytest.skip("paper CSV not available")
    with TABLE2_CSV.open() as handle:
        rows = {
            (r["bridge_state"], int(r["stiffness_loss_percent"]) / 100): (
                float(r["f1_hz"]),
                float(r["relative_change_percent"]),
            )
            for r in csv.DictReader(handle)
            if r["bridge_state"] != "healthy"
        }
    assert rows == PAPER_TABLE2


def test_triangular_loss_peaks_at_the_centre_and_vanishes_at_half_length() -> None:
    damage = Damage(0.3, "full_through", centre_x_m=10.0, shape="triangular")
    x_m = np.array([10.0, 10.75, 9.25, 11.5, 8.5, 12.0, 0.0])
    factor = stiffness_factor(damage, x_m, np.full(x_m.size, 4.0), width_m=9.0)
    np.testing.assert_allclose(factor, [0.7, 0.85, 0.85, 1.0, 1.0, 1.0, 1.0])


def test_extents_cover_the_loaded_half_the_other_half_or_both() -> None:
    y_m = np.array([0.2, 2.25, 4.4, 4.6, 8.8])
    x_m = np.full(y_m.size, 8.0)

    def lost(extent: str) -> np.ndarray:
        return 1.0 - stiffness_factor(Damage(0.1, extent), x_m, y_m, width_m=9.0)

    np.testing.assert_allclose(lost("full_through"), 0.1)
    np.testing.assert_allclose(lost("part_through_1"), [0.1, 0.1, 0.1, 0.0, 0.0])
    np.testing.assert_allclose(lost("part_through_2"), [0.0, 0.0, 0.0, 0.1, 0.1])
    uniform = stiffness_factor(Damage(0.1), np.array([6.5, 9.5, 6.4, 9.6]), np.full(4, 1.0), 9.0)
    np.testing.assert_allclose(uniform, [0.9, 0.9, 1.0, 1.0])


def test_invalid_damage_is_refused() -> None:
    with pytest.raises(ValueError):
        Damage(1.0)
    with pytest.raises(ValueError):
        Damage(0.1, "half")  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        Damage(0.1, shape="parabolic")  # type: ignore[arg-type]


def test_damage_lowers_stiffness_only() -> None:
    healthy, damaged = PlateModel(), PlateModel(damage=Damage(0.3))
    assert abs(healthy.M - damaged.M).max() == 0.0
    # Energy of any displacement field drops, never rises.
    u = np.random.default_rng(1).standard_normal(healthy.n_dof)
    assert u @ (damaged.K @ u) < u @ (healthy.K @ u)


def test_healthy_deck_rounds_to_table2(healthy_f1_hz: float) -> None:
    assert abs(healthy_f1_hz - 4.24) < 0.005


@pytest.mark.parametrize(
    ("key", "damage"),
    list(table2_damages().items()),
    ids=[f"{extent}-{round(100 * loss)}pct" for extent, loss in table2_damages()],
)
def test_uniform_loss_at_8_m_reproduces_table2(healthy_f1_hz: float, key, damage: Damage) -> None:
    paper_f1_hz, paper_change_percent = PAPER_TABLE2[key]
    f1_hz = _f1_hz(damage)
    change_percent = 100.0 * (f1_hz / healthy_f1_hz - 1.0)
    assert abs(change_percent - paper_change_percent) <= TOLERANCE_POINTS
    # The printed frequency is our frequency rounded to the printed digits.
    digits = len(str(paper_f1_hz).split(".")[1])
    assert abs(f1_hz - paper_f1_hz) <= 0.5 * 10.0**-digits


def test_damage_position_mirrors_about_midspan() -> None:
    # The deck and its first mode are symmetric, so 8 m and 12 m are the same f1.
    left = _f1_hz(Damage(0.3, "part_through_1", centre_x_m=8.0))
    right = _f1_hz(Damage(0.3, "part_through_1", centre_x_m=12.0))
    assert left == pytest.approx(right, rel=1e-10)


def test_part_through_halves_give_the_same_first_frequency() -> None:
    # The first mode is symmetric about the deck centre line y = 4.5 m.
    loaded_half_hz = _f1_hz(Damage(0.3, "part_through_1"))
    assert loaded_half_hz == pytest.approx(_f1_hz(Damage(0.3, "part_through_2")), rel=1e-10)


def test_no_triangular_loss_position_reaches_table2_full_through(healthy_f1_hz: float) -> None:
    # DESIGN.md's claim: the triangular shape of the paper's text cannot give -5.23 %.
    # Scan the centre over the span (symmetric, so one half); midspan is the worst
    # case and still loses under 3 %.
    centres_m = np.arange(2.0, 10.01, 2.0)
    changes = [
        100.0 * (_f1_hz(Damage(0.3, centre_x_m=c, shape="triangular")) / healthy_f1_hz - 1.0)
        for c in centres_m
    ]
    assert np.argmin(changes) == len(centres_m) - 1  # midspan is the largest drop
    assert min(changes) > -3.0
    assert min(changes) - PAPER_TABLE2[("full_through", 0.3)][1] > 2.0
