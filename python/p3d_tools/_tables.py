"""Results that show as tables in Jupyter and convert to DataFrames.

``Report`` is the ``eval --json`` document (a dict, equal to the CLI's JSON);
``PerImage`` the per-image rows (a list of dicts). Both render as an HTML
table (``_repr_html_``) and convert with ``to_pandas()`` / ``to_polars()``
when that library is installed; neither is required.
"""
from html import escape
from typing import Any, Dict, List


def _import(name: str, what: str) -> Any:
    try:
        return __import__(name)
    except ImportError as e:
        raise ImportError(f"{what} needs {name}, which is not installed (pip install {name})") from e


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)) and len(v) == 2 and all(isinstance(x, float) for x in v):
        return f"[{v[0]:.4g}, {v[1]:.4g}]"
    return escape(str(v))


def _html(rows: List[Dict[str, Any]], caption: str = "") -> str:
    cols: List[str] = []
    for r in rows:
        cols.extend(k for k in r if k not in cols)
    head = "".join(f"<th>{escape(c)}</th>" for c in cols)
    body = "".join(
        "<tr>" + "".join(f"<td>{_cell(r.get(c, ''))}</td>" for c in cols) + "</tr>" for r in rows
    )
    cap = f"<caption>{escape(caption)}</caption>" if caption else ""
    return f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


class PerImage(list):
    """Per-image rows (id, [protocol,] the metrics, valid_pixels): a list of dicts.

    Example:
        >>> rows = ev.per_image()
        >>> rows.to_pandas().sort_values("abs_rel").tail()   # the worst images
    """

    def _repr_html_(self) -> str:
        return _html(list(self), f"{len(self)} row(s)")

    def to_pandas(self) -> Any:
        """A pandas DataFrame, one row per image (and preset)."""
        pd = _import("pandas", "to_pandas()")
        return pd.DataFrame.from_records(list(self))

    def to_polars(self) -> Any:
        """A polars DataFrame, one row per image (and preset)."""
        pl = _import("polars", "to_polars()")
        return pl.DataFrame(list(self))


class Report(dict):
    """The ``p3d-tools eval --json`` document (a dict), shown as a table of the
    means (with the bootstrap intervals when there are some), one row per preset.

    Example:
        >>> doc = ev.result(bootstrap=1000)
        >>> doc                      # in Jupyter: protocol, images, metrics [CI]
        >>> doc.to_pandas()          # one row per preset: the metrics and their CIs
    """

    def summary(self) -> List[Dict[str, Any]]:
        """One flat row per preset: protocol, dataset, split, images,
        valid_pixels, each metric, and METRIC_lo / METRIC_hi with a bootstrap."""
        docs = self.get("results") or [self]
        rows = []
        for d in docs:
            row: Dict[str, Any] = {k: d.get(k) for k in ("protocol", "dataset", "split", "images", "valid_pixels")}
            if "set" in d:
                row = {"set": d["set"], **row}
            for k, v in (d.get("metrics") or {}).items():
                row[k] = v
                ci = (d.get("metrics_ci") or {}).get(k)
                if ci is not None:
                    row[f"{k}_lo"], row[f"{k}_hi"] = ci
            rows.append(row)
        return rows

    def _repr_html_(self) -> str:
        rows = []
        for r in self.summary():
            shown = {k: v for k, v in r.items() if not k.endswith(("_lo", "_hi"))}
            for k in list(shown):
                if f"{k}_lo" in r:
                    shown[k] = f"{_cell(r[k])} [{_cell(r[k + '_lo'])}, {_cell(r[k + '_hi'])}]"
            rows.append(shown)
        failed = len(self.get("failed") or [])
        return _html(rows, f"{failed} failed" if failed else "")

    def to_pandas(self) -> Any:
        """The summary rows as a pandas DataFrame (one row per preset)."""
        pd = _import("pandas", "to_pandas()")
        return pd.DataFrame.from_records(self.summary())

    def to_polars(self) -> Any:
        """The summary rows as a polars DataFrame (one row per preset)."""
        pl = _import("polars", "to_polars()")
        return pl.DataFrame(self.summary())
