"""The plots' axis labels and units against docs/config.md (issue 24, item 8).

Each configuration key's label (:func:`capswim.plots.drawing.axis_label`)
has the unit of its row in docs/config.md (or none, as the row) and its
symbol or expression; each time-series quantity's label the unit of
timeseries_columns.csv, whose length and time units are those docs/config.md
states. The figures' own labels are checked in tests/test_run_figures.py,
tests/test_movie.py and tests/test_study_plots.py (figure_runs.undocumented_labels).
"""

from __future__ import annotations

import pytest

from capswim.plots import drawing
from figure_runs import (CONFIG_DOC, config_label_problem, config_rows, quantity_label_problem,
                         split_label)


def test_the_config_tables_are_read():
    rows = config_rows()
    assert len(rows) > 40
    assert rows["capsule.bending"] == ("bending modulus `E_b / (G_s a_s^2)`", [])
    assert rows["field.amplitude"] == ("`A_m` (paper: 30 static, 40 rotating)", ["mu a_s^2 U0"])


@pytest.mark.parametrize("key", sorted(drawing._LABELS))
def test_each_parameter_label_has_its_documented_unit(key):
    assert config_label_problem(key, drawing.axis_label(key), config_rows()) is None


def test_the_check_catches_a_wrong_unit():
    rows = config_rows()
    assert "not the documented" in config_label_problem(
        "capsule.bending", r"$E_b$ ($\mu U_0 a_s^2$)", rows)          # the label that lied
    assert "has no unit" in config_label_problem("field.amplitude", r"$A_m$", rows)
    assert "is not in docs" in config_label_problem("capsule.Ca", r"$Ca = G_s / \mu$", rows)
    assert config_label_problem("squirmer.theta_deg", r"$\theta$ (deg)", rows) is None
    assert split_label(r"$E_b / (G_s a_s^2)$") == (r"$E_b / (G_s a_s^2)$", None)


@pytest.mark.parametrize("name", sorted(drawing._QUANTITIES))
def test_each_quantity_label_has_the_unit_of_its_column(name):
    assert quantity_label_problem(name, drawing.quantity_label(name)) is None


def test_the_columns_use_the_units_of_docs_config():
    text = CONFIG_DOC.read_text()
    assert "Lengths are in squirmer radii `a_s`" in text and "time is in `a_s / U0`" in text
    assert quantity_label_problem("t", r"$t$ ($U_0 / a_s$)") is not None
    assert quantity_label_problem("d_max", r"$d_{max}$ ($a_s$)") is not None
