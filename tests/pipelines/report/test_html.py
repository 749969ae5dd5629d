"""The report's table writer: units in headers, sensible precision, yes/no coloured by meaning."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd

from workbench.pipelines.report.html import Section, header, number, render, styled_table


def test_headers_carry_the_units_of_the_column_names():
    assert header("force_n") == "force [N]"
    assert header("stiffness_n_per_m") == "stiffness [N/m]"
    assert header("omega_rad_s") == "omega [rad/s]"
    assert header("worst_overshoot_pct") == "worst overshoot [%]"
    assert header("iae_n_s") == "iae [N s]"
    assert header("k", {"k": "N/duty"}) == "k [N/duty]"
    assert header("label") == "label"


def test_numbers_have_a_sensible_precision():
    assert number(0.12345678901234) == "0.1235"
    assert number(10779.123456) == "10779"
    assert number(float("nan")) == "–" and number(None) == "–"
    assert number(2.5e-7) == "2.500e-07"
    assert number({"k": 10779.1234567, "t1_s": 0.126512345}) == "k = 10779, t1_s = 0.1265"


def test_yes_no_is_coloured_by_what_it_means():
    df = pd.DataFrame({"label": ["a", "b"], "passed": [True, False], "limited": [True, False],
                       "x_s": [0.123456789, np.nan]})
    out = styled_table(df, good={"limited": False})
    assert out.startswith('<div class="tbl">')  # the scroll box
    cells = re.findall(r'<td [^>]*class="([^"]*)"[^>]*>([^<]*)</td>', out)
    by_text = [(c.split()[-1], t) for c, t in cells]
    assert ("good", "yes") in by_text and ("bad", "no") in by_text      # passed: yes is good
    assert ("bad", "yes") in by_text and ("good", "no") in by_text      # limited: yes is bad
    assert "x [s]" in out and "0.1235" in out and "0.123456789" not in out
    assert ("l", "a") in by_text  # text left-aligned


def test_render_puts_sections_in_order_with_anchors():
    s1 = Section("Summary", anchor="summary").text("first")
    s2 = Section("Other").details("more", "<p>inside</p>")
    html = render("t", [s1, s2])
    assert html.index('id="summary"') < html.index('id="s1"')
    assert "<details><summary>more</summary><p>inside</p></details>" in html
    assert "http://" not in html.replace("http://www.w3.org", "") and "https://" not in html
