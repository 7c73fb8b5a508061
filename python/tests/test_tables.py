"""Report and PerImage: Jupyter tables and DataFrames (pandas, polars optional)."""
import sys

import pytest

import p3d_tools
from conftest import FIXTURES, cli_json

NYU = FIXTURES / "eval" / "nyu"


@pytest.fixture
def evaluator(nyu_pair):
    gt, pred = nyu_pair
    ev = p3d_tools.Evaluator("nyu", "all")
    ev.add(gt, pred, id="00000")
    ev.add(gt, pred * 1.05, id="00001")
    return ev


def test_report_is_the_cli_document_and_renders(nyu_pair):
    doc = p3d_tools.evaluate_dirs(NYU / "gt", NYU / "pred", dataset="nyu", bootstrap=50)
    assert isinstance(doc, p3d_tools.Report) and isinstance(doc, dict)
    assert doc == cli_json("--dataset", "nyu", "--bootstrap", "50", "--gt", NYU / "gt", "--pred", NYU / "pred")
    html = doc._repr_html_()
    assert html.startswith("<table>") and "<th>abs_rel</th>" in html and "p3depth" in html
    assert f"{doc['metrics']['abs_rel']:.4g} [" in html
    (row,) = doc.summary()
    assert row["abs_rel"] == doc["metrics"]["abs_rel"]
    assert (row["abs_rel_lo"], row["abs_rel_hi"]) == tuple(doc["metrics_ci"]["abs_rel"])


def test_per_image_and_all_presets(evaluator):
    rows = evaluator.per_image()
    assert isinstance(rows, p3d_tools.PerImage) and len(rows) == 2 * len(evaluator.result()["results"])
    assert "<td>00001</td>" in rows._repr_html_()
    doc = evaluator.result()
    assert isinstance(doc, p3d_tools.Report)
    assert [r["protocol"] for r in doc.summary()] == [r["protocol"] for r in doc["results"]]
    assert "zoedepth" in doc._repr_html_()


def test_to_pandas(evaluator):
    pd = pytest.importorskip("pandas")
    df = evaluator.per_image().to_pandas()
    assert isinstance(df, pd.DataFrame) and len(df) == len(evaluator.per_image())
    assert list(df.columns[:2]) == ["id", "protocol"]
    assert df["abs_rel"].tolist() == [r["abs_rel"] for r in evaluator.per_image()]
    s = evaluator.result(bootstrap=20).to_pandas()
    assert len(s) == len(evaluator.result()["results"]) and "abs_rel_hi" in s.columns


def test_to_polars(evaluator):
    pl = pytest.importorskip("polars")
    df = evaluator.per_image().to_polars()
    assert isinstance(df, pl.DataFrame) and df.height == len(evaluator.per_image())
    assert df["abs_rel"].to_list() == [r["abs_rel"] for r in evaluator.per_image()]
    assert evaluator.result().to_polars().height == len(evaluator.result()["results"])


def test_a_missing_library_is_named(evaluator, monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)
    monkeypatch.setitem(sys.modules, "polars", None)
    with pytest.raises(ImportError, match="pip install pandas"):
        evaluator.per_image().to_pandas()
    with pytest.raises(ImportError, match="pip install polars"):
        evaluator.result().to_polars()
