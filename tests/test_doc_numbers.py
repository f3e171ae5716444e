"""The results README.md and docs/guide quote equal the committed result files they come from
(scripts/doc_numbers.py), and no result is quoted without a source."""

from __future__ import annotations

import shutil
from pathlib import Path

import pandas as pd
import pytest

from helpers import load_script

doc_numbers = load_script("doc_numbers")


def all_marks() -> list:
    return [mark for page in doc_numbers.pages() for mark in doc_numbers.marks(page)]


def test_every_quoted_number_and_table_equals_its_source():
    differ = [f"{mark.page.name}:{mark.line}: {mark.name} reads {mark.text!r}, its source gives "
              f"{doc_numbers.expected(mark)!r}" for mark in all_marks() if mark.text != doc_numbers.expected(mark)]
    assert not differ, "run python scripts/doc_numbers.py:\n" + "\n".join(differ)
    assert doc_numbers.main(["--check"]) == 0


def test_no_result_is_quoted_without_a_source():
    unsourced = [line for page in doc_numbers.pages() for line in doc_numbers.unsourced(page)]
    assert not unsourced, ("numbers that look like results, neither marked (scripts/doc_numbers.py) nor in its "
                           "NOT_RESULTS:\n" + "\n".join(unsourced))


def test_every_registered_number_is_quoted_and_every_allowed_text_occurs():
    used = {(mark.kind, mark.name) for mark in all_marks()}
    registered = {("number", name) for name in doc_numbers.NUMBERS} | {("table", name) for name in doc_numbers.TABLES}
    assert registered - used == set(), "registered but quoted nowhere"
    text = "\n".join(page.read_text(encoding="utf-8") for page in doc_numbers.pages())
    assert [entry.text for entry in doc_numbers.NOT_RESULTS if entry.text not in text] == []


def test_an_unknown_marker_name_is_refused(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("It scores <!-- n:no_such_number -->0.5<!-- /n -->.\n", encoding="utf-8")
    (mark,) = doc_numbers.marks(page)
    with pytest.raises(ValueError, match="page.md:1: unknown number name 'no_such_number'"):
        doc_numbers.expected(mark)


def test_the_quote_follows_its_result_file(tmp_path):
    """The number is parsed from the file: a changed result file changes the quote and the rewrite."""
    source = doc_numbers.ROOT / doc_numbers.TD3_150K / "aggregates.csv"
    copy = tmp_path / doc_numbers.TD3_150K / "aggregates.csv"
    copy.parent.mkdir(parents=True)
    shutil.copy(source, copy)
    assert doc_numbers.NUMBERS["td3_150k_iqm"].text(tmp_path) == "0.583"
    table = pd.read_csv(copy)
    table.loc[(table["controller"] == "td3") & (table["train_env"] == "surrogate")
              & (table["climate"] == "greensboro"), "iqm"] = 0.6125
    table.to_csv(copy, index=False)
    quoted = "IQM of <!-- n:td3_150k_iqm -->0.583<!-- /n --> on the truth"
    assert doc_numbers.rewritten(quoted, Path("page.md"), tmp_path) == \
        "IQM of <!-- n:td3_150k_iqm -->0.613<!-- /n --> on the truth"


def test_the_benchmark_cpu_time_is_the_sum_over_its_job_files(tmp_path):
    jobs = tmp_path / doc_numbers.BENCHMARK / "jobs"
    jobs.mkdir(parents=True)
    for name, cpu_s in (("a", 3600.0), ("b", 1800.0), ("c", None)):
        (jobs / f"{name}.json").write_text(f'{{"cpu_s": {"null" if cpu_s is None else cpu_s}}}', encoding="utf-8")
    assert doc_numbers.NUMBERS["benchmark_cpu_s"].text(tmp_path) == "5,400"
    assert doc_numbers.NUMBERS["benchmark_cpu_h"].text(tmp_path) == "1.50"
    assert doc_numbers.NUMBERS["benchmark_cpu_h_2_cores"].text(tmp_path) == "0.75"


@pytest.mark.parametrize("text, found", [
    ("the run took 189 s", ["189 s"]),
    ("948 tests in 361 s", ["948 tests", "361 s"]),
    ("at 1.41k steps/s", ["1.41k steps/s"]),
    ("MAE 0.086 / 0.051 / 0.055 K", ["0.086", "0.051", "0.055", "0.086 / 0.051 / 0.055 K"]),
    ("0.9-1.7 K cooler", ["0.9-1.7 K"]),
    ("costs 18.5 % less", ["18.5 %"]),
    ("13-21x the rate", ["13-21x"]),
    ("an [IQM](glossary.md#iqm) of 0.583 on", ["0.583"]),
    ("| what | measured |\n|---|---:|\n| a cost | -0.42 |", ["-0.42"]),
    ("fans draw 317 kW, 7.61 MWh, costs 5,238 EUR", ["317 kW", "7.61 MWh", "5,238 EUR"]),
    ("a 2 x 16 network, 139 kW/K, 60 EUR/MWh, constant-0.2, v1.4.0, 1 K·h", []),
])
def test_result_numbers_finds_what_looks_like_a_result(text, found):
    assert sorted(number for _, number in doc_numbers.result_numbers(text)) == sorted(found)


def test_a_marked_or_allowed_number_is_not_unsourced(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("It took <!-- n:main_job_total_s -->189<!-- /n --> s, every 15 min, and 12 s more.\n",
                    encoding="utf-8")
    assert doc_numbers.unsourced(page) == [f"{page}:1: '12 s'"]
