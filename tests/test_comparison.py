"""comparison.md's verdicts on constructed metrics: a tie of proposed and Adam-only is called a tie."""

import re
from pathlib import Path

from wpl_mbd.report.comparison import comparison_markdown

NOTES = Path(__file__).resolve().parents[1] / "docs" / "paper-notes.md"
TIE_NOTE = 'docs/paper-notes.md §16, "What the faithful reading gives"'


def _rows(n: int) -> list[dict]:
    return [
        {
            "iteration": t,
            "force_function": 0.0,
            "max_force_N": 0.5,
            "mean_force_N": 0.25,
            "mean_path_error_m": 0.01,
            "max_path_error_m": 0.02,
            "period_s": 30.0,
            "waypoints_added": 0,
        }
        for t in range(1, n + 1)
    ]


def _metrics(conv: dict, alt: dict) -> dict:
    return {
        m: {"iterations": _rows(8), "iterations_to_converge": conv[m], "iterations_to_converge_alternative": alt[m]}
        for m in ("proposed", "adam", "ilc", "none")
    }


def _row(text: str, quantity: str) -> str:
    (line,) = [line for line in text.splitlines() if line.startswith(f"| {quantity} |")]
    return line


def test_proposed_and_adam_at_the_same_iteration_are_a_tie_with_the_explanation():
    conv = {"proposed": 2, "adam": 2, "ilc": 6, "none": None}
    alt = {"proposed": 6, "adam": None, "ilc": None, "none": None}
    text = comparison_markdown("paper-sim", _metrics(conv, alt), "force_function_zero", 0.015, 8)
    assert _row(text, "iterations to converge, proposed") == (
        f"| iterations to converge, proposed | 3 | 2 | 6 | faster than the paper; tie with adam ({TIE_NOTE}) |"
    )
    assert _row(text, "iterations to converge, adam") == (
        f"| iterations to converge, adam | 5 | 2 | not within the run | faster than the paper; "
        f"tie with proposed ({TIE_NOTE}) |"
    )
    assert _row(text, "iterations to converge, ilc") == (
        "| iterations to converge, ilc | 7 | 6 | not within the run | faster than the paper |"
    )
    assert _row(text, "ordering proposed < adam < ilc") == (
        "| ordering proposed < adam < ilc | 3 < 5 < 7 | 2, 2, 6 | 6, not within the run, not within the run | "
        f"proposed < adam: tie (both at iteration 2; {TIE_NOTE}); adam < ilc: yes "
        "(alternative: proposed < adam: yes; adam < ilc: undetermined (neither within the run)) |"
    )
    assert "proposed < adam: no" not in text


def test_no_tie_where_the_iterations_differ():
    conv = {"proposed": 3, "adam": 5, "ilc": 5, "none": None}
    alt = {"proposed": None, "adam": 4, "ilc": None, "none": None}
    text = comparison_markdown("paper-sim", _metrics(conv, alt), "force_function_zero", 0.015, 8)
    assert _row(text, "iterations to converge, proposed").endswith("| matches |")
    assert _row(text, "iterations to converge, adam").endswith("| matches |")
    assert _row(text, "ordering proposed < adam < ilc").endswith(
        "| proposed < adam: yes; adam < ilc: tie (both at iteration 5) "
        "(alternative: proposed < adam: no; adam < ilc: yes) |"
    )
    assert "§16" not in text


def test_the_tie_note_names_an_existing_section_of_the_paper_notes():
    headings = re.findall(r"^## (\d+)\. (.+)$", NOTES.read_text(), flags=re.MULTILINE)
    assert ("16", "What the faithful reading gives (paper-sim), and why") in headings
