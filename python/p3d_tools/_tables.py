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


class _Frames:
    """to_pandas() / to_polars() of the rows summary() gives."""

    def summary(self) -> List[Dict[str, Any]]:
        raise NotImplementedError

    def to_pandas(self) -> Any:
        """The summary rows as a pandas DataFrame."""
        pd = _import("pandas", "to_pandas()")
        return pd.DataFrame.from_records(self.summary())

    def to_polars(self) -> Any:
        """The summary rows as a polars DataFrame."""
        pl = _import("polars", "to_polars()")
        return pl.DataFrame(self.summary())


class Report(_Frames, dict):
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


class Comparison(_Frames, dict):
    """The ``p3d-tools compare --json`` document (a dict), shown as one row
    per metric: both sets' figures, B - A, its interval, p and the images B
    wins.

    Example:
        >>> doc = p3d_tools.compare_evaluators(ev_base, ev_ours, names=["base", "ours"])
        >>> doc                      # in Jupyter: the paired table
        >>> doc.to_pandas().set_index("metric").loc["abs_rel", "p"]
    """

    def summary(self) -> List[Dict[str, Any]]:
        """One flat row per metric (and per depth band, with a band column):
        metric, A's and B's figures under their names, diff, ci_lo, ci_hi, p,
        permutation, b_better."""
        names = self.get("names") or ["A", "B"]
        blocks = [(None, self.get("metrics") or {})]
        for band in self.get("bands") or []:
            lo, hi = band["range"]
            blocks.append((f"[{lo:g}, {hi:g}) m", band.get("metrics") or {}))
        rows = []
        for band, metrics in blocks:
            for metric, v in metrics.items():
                row: Dict[str, Any] = {} if band is None else {"band": band}
                row.update({"metric": metric, names[0]: v["a"], names[1]: v["b"], "diff": v["diff"],
                            "ci_lo": v["ci"][0], "ci_hi": v["ci"][1], "p": v["p"],
                            "permutation": v["permutation"], "b_better": v["b_better"]})
                rows.append(row)
        return rows

    def _repr_html_(self) -> str:
        names = self.get("names") or ["A", "B"]
        caption = (f"{names[1]} - {names[0]} under {self.get('protocol')} on {self.get('dataset')}: "
                   f"{self.get('images')} image(s) in common")
        missing, failed = len(self.get("missing") or []), len(self.get("failed") or [])
        if missing or failed:
            caption += f"; {missing} missing, {failed} failed"
        return _html(self.summary(), caption)
