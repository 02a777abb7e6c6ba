"""A non-finite value anywhere in an uploaded identification CSV is refused (422) naming the file, the column and
the row: in a column the identification reads or not, written as nan, inf, -inf, an empty cell or text."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.server import create_app
from app.settings import Settings
from tests.app.test_identify_api import base_forward_csv

CLEAN = base_forward_csv()


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    settings = Settings(data_dir=Path(tmp_path_factory.mktemp("identify-nan")), console=False)
    with TestClient(create_app(settings)) as c:
        yield c


def _with_extra_column(cell: str, row: int) -> str:
    """The clean log with a column the identification does not read (``ref_base_linear``), ``cell`` at ``row``."""
    header, *rows = CLEAN.strip().split("\n")
    out = [header + ",ref_base_linear"] + [f"{line},{cell if i + 1 == row else '0.5'}" for i, line in enumerate(rows)]
    return "\n".join(out) + "\n"


def _with_cell(column: int, cell: str, row: int) -> str:
    header, *rows = CLEAN.strip().split("\n")
    cells = rows[row - 1].split(",")
    cells[column] = cell
    rows[row - 1] = ",".join(cells)
    return "\n".join([header, *rows]) + "\n"


@pytest.mark.parametrize(("text", "column", "row"), [
    (_with_extra_column("nan", 7), "ref_base_linear", 7),
    (_with_extra_column("inf", 4000), "ref_base_linear", 4000),
    (_with_extra_column("-inf", 1), "ref_base_linear", 1),
    (_with_extra_column("", 12), "ref_base_linear", 12),
    (_with_extra_column("abc", 99), "ref_base_linear", 99),
    (_with_cell(3, "inf", 250), "tau_r", 250),
    (_with_cell(0, "NaN", 3), "t", 3),
])
def test_a_non_finite_cell_is_refused_naming_file_column_and_row(client: TestClient, text: str, column: str,
                                                                 row: int) -> None:
    r = client.post("/identify", json={"csv": [{"name": "clean.csv", "text": CLEAN}, {"name": "lab-7.csv", "text": text}]})
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert "csv.1 (lab-7.csv)" in detail and f"column '{column}', data row {row}:" in detail and "finite" in detail, detail


def test_the_clean_log_is_accepted(client: TestClient) -> None:
    """The answer that must pass: the same log without the bad cell is queued."""
    r = client.post("/identify", json={"csv": [{"name": "lab-7.csv", "text": _with_extra_column("0.25", 7)}]})
    assert r.status_code == 202, r.text
