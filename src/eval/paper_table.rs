//! The summary as papers print it: A.Rel, S.Rel, RMSE, RMSElog, Log10 and the
//! three delta accuracies, in that order, one row per prediction set (or
//! protocol), as an aligned table, Markdown, LaTeX (booktabs, best value per
//! column in bold) or CSV; with a bootstrap, the interval under each value.
use crate::eval::metric_set::MetricSet;
use crate::eval::metrics::Metrics;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    Table,
    Markdown,
    Latex,
    Csv,
}

/// One row: a label (the prediction set's name or the protocol), its means
/// and, with a bootstrap, the interval of each metric (in `Metrics` order).
#[derive(Clone, Debug)]
pub struct Row {
    pub label: String,
    /// Which metrics `metrics` holds (the papers' or the KITTI devkit's).
    pub set: MetricSet,
    pub metrics: Metrics,
    pub ci: Option<[(f64, f64); 9]>,
}

/// One printed column: (metric index in `Metrics::values`, plain header, LaTeX
/// header, lower is better, factor, CSV name).
pub type Column = (usize, &'static str, &'static str, bool, f64, &'static str);

/// The papers' columns.
const COLUMNS: [Column; 8] = [
    (0, "A.Rel ↓", r"A.Rel $\downarrow$", true, 1.0, "abs_rel"),
    (1, "S.Rel ↓", r"S.Rel $\downarrow$", true, 1.0, "sq_rel"),
    (2, "RMSE ↓", r"RMSE $\downarrow$", true, 1.0, "rmse"),
    (3, "RMSElog ↓", r"RMSElog $\downarrow$", true, 1.0, "rmse_log"),
    (4, "Log10 ↓", r"Log10 $\downarrow$", true, 1.0, "log10"),
    (6, "δ<1.25 ↑", r"$\delta<1.25$ $\uparrow$", false, 1.0, "d1"),
    (7, "δ<1.25² ↑", r"$\delta<1.25^2$ $\uparrow$", false, 1.0, "d2"),
    (8, "δ<1.25³ ↑", r"$\delta<1.25^3$ $\uparrow$", false, 1.0, "d3"),
];

/// The KITTI evaluation server's table (the P3Depth paper's "Results of KITTI
/// Evaluation Server"): SILog, sqErrorRel, absErrorRel (x100), iRMSE (x1000).
const SERVER_COLUMNS: [Column; 4] = [
    (6, "SILog ↓", r"SILog $\downarrow$", true, 100.0, "SILog"),
    (
        8,
        "sqErrorRel ↓",
        r"sqErrorRel $\downarrow$",
        true,
        100.0,
        "sqErrorRel",
    ),
    (
        7,
        "absErrorRel ↓",
        r"absErrorRel $\downarrow$",
        true,
        100.0,
        "absErrorRel",
    ),
    (3, "iRMSE ↓", r"iRMSE $\downarrow$", true, 1000.0, "iRMSE"),
];

fn columns(rows: &[Row]) -> &'static [Column] {
    match rows.first().map_or(MetricSet::Eigen, |r| r.set) {
        MetricSet::Eigen => &COLUMNS,
        MetricSet::KittiDevkit => &SERVER_COLUMNS,
    }
}

/// One row per protocol result (label: the protocol, or the prediction set), with its bootstrap
/// interval when there is one; results without a scored image are left out.
pub fn rows_of(results: &[crate::eval::result::ProtocolResult]) -> Vec<Row> {
    // Rows are named by prediction set when there are several, by protocol
    // otherwise, by both when there are several of each.
    let several_protocols = results
        .iter()
        .any(|r| r.config.protocol.name != results[0].config.protocol.name);
    results
        .iter()
        .flat_map(|r| {
            let protocol = r.config.protocol.name;
            let label = match &r.set {
                Some(set) if several_protocols => format!("{set} / {protocol}"),
                Some(set) => set.clone(),
                None => protocol.to_string(),
            };
            let whole = r.mean().map(|m| Row {
                label: label.clone(),
                set: r.config.protocol.metric_set,
                metrics: m,
                ci: r.ci.as_ref().map(|b| b.bounds),
            });
            // `--depth-bands`: a row per band under the whole images' row.
            let bands = r.band_means().into_iter().enumerate().filter_map(|(k, b)| {
                let label = format!("{label} {}", crate::eval::report::band_name(b.range));
                b.metrics.map(|m| Row {
                    label,
                    set: r.config.protocol.metric_set,
                    metrics: m,
                    ci: r.ci.as_ref().and_then(|x| x.band_bounds.get(k).copied()),
                })
            });
            whole.into_iter().chain(bands).collect::<Vec<_>>()
        })
        .collect()
}

pub fn render(rows: &[Row], format: Format, decimals: usize) -> String {
    let generic: Vec<ValueRow> = rows
        .iter()
        .map(|r| ValueRow {
            label: r.label.clone(),
            values: r.metrics.values().to_vec(),
            ci: r.ci.map(|ci| ci.to_vec()),
        })
        .collect();
    render_values(&generic, columns(rows), format, decimals)
}

/// A row of any metric set: its label, its values in the set's order and, with
/// a bootstrap, each value's interval.
#[derive(Clone, Debug)]
pub struct ValueRow {
    pub label: String,
    pub values: Vec<f64>,
    pub ci: Option<Vec<(f64, f64)>>,
}

/// The iBims-1 table as Koch et al. print it: rel, log10, RMS, the three
/// threshold accuracies, the planarity, boundary and directed depth errors
/// (DDE in %, as the paper's table gives them). Indices into
/// [`crate::eval::ibims::NAMES`].
pub const IBIMS_COLUMNS: [Column; 13] = [
    (0, "rel ↓", r"rel $\downarrow$", true, 1.0, "rel"),
    (3, "log10 ↓", r"log10 $\downarrow$", true, 1.0, "log10"),
    (2, "RMS ↓", r"RMS $\downarrow$", true, 1.0, "rms"),
    (4, "δ<1.25 ↑", r"$\delta<1.25$ $\uparrow$", false, 1.0, "thr1"),
    (5, "δ<1.25² ↑", r"$\delta<1.25^2$ $\uparrow$", false, 1.0, "thr2"),
    (6, "δ<1.25³ ↑", r"$\delta<1.25^3$ $\uparrow$", false, 1.0, "thr3"),
    (
        10,
        "PE_plan cm ↓",
        r"$\varepsilon_{PE}^{plan}$ $\downarrow$",
        true,
        1.0,
        "pe_fla",
    ),
    (
        11,
        "PE_orie ° ↓",
        r"$\varepsilon_{PE}^{orie}$ $\downarrow$",
        true,
        1.0,
        "pe_ori",
    ),
    (
        12,
        "DBE_acc px ↓",
        r"$\varepsilon_{DBE}^{acc}$ $\downarrow$",
        true,
        1.0,
        "dbe_acc",
    ),
    (
        13,
        "DBE_comp px ↓",
        r"$\varepsilon_{DBE}^{comp}$ $\downarrow$",
        true,
        1.0,
        "dbe_com",
    ),
    (
        7,
        "DDE_0 % ↑",
        r"$\varepsilon_{DDE}^{0}$ $\uparrow$",
        false,
        100.0,
        "dde_0",
    ),
    (
        9,
        "DDE_- % ↓",
        r"$\varepsilon_{DDE}^{-}$ $\downarrow$",
        true,
        100.0,
        "dde_m",
    ),
    (
        8,
        "DDE_+ % ↓",
        r"$\varepsilon_{DDE}^{+}$ $\downarrow$",
        true,
        100.0,
        "dde_p",
    ),
];

/// Renders rows of any metric set under `cols` (each column's index points
/// into the rows' values).
pub fn render_values(rows: &[ValueRow], cols: &[Column], format: Format, decimals: usize) -> String {
    let num = |v: f64| format!("{v:.decimals$}");
    let interval = |(lo, hi): (f64, f64), f: f64| format!("[{}, {}]", num(lo * f), num(hi * f));
    let values = |r: &ValueRow| -> Vec<String> { cols.iter().map(|c| num(r.values[c.0] * c.4)).collect() };
    let intervals = |r: &ValueRow| -> Option<Vec<String>> {
        r.ci.as_ref()
            .map(|ci| cols.iter().map(|c| interval(ci[c.0], c.4)).collect())
    };
    match format {
        Format::Csv => {
            let mut header = vec!["name".to_string()];
            for n in cols.iter().map(|c| c.5) {
                header.push(n.to_string());
                if rows.iter().any(|r| r.ci.is_some()) {
                    header.extend([format!("{n}_lo"), format!("{n}_hi")]);
                }
            }
            let mut out = header.join(",") + "\n";
            for r in rows {
                let mut cells = vec![csv_field(&r.label)];
                for c in cols {
                    cells.push(num(r.values[c.0] * c.4));
                    if let Some(ci) = &r.ci {
                        cells.extend([num(ci[c.0].0 * c.4), num(ci[c.0].1 * c.4)]);
                    }
                }
                out += &(cells.join(",") + "\n");
            }
            out
        }
        Format::Table | Format::Markdown => {
            let mut grid: Vec<Vec<String>> = vec![std::iter::once(String::new())
                .chain(cols.iter().map(|c| c.1.to_string()))
                .collect()];
            for r in rows {
                grid.push(std::iter::once(r.label.clone()).chain(values(r)).collect());
                if let Some(ci) = intervals(r) {
                    grid.push(std::iter::once(String::new()).chain(ci).collect());
                }
            }
            let width: Vec<usize> = (0..grid[0].len())
                .map(|i| grid.iter().map(|row| row[i].chars().count()).max().unwrap_or(0))
                .collect();
            let pad = |s: &str, w: usize, left: bool| {
                let fill = " ".repeat(w - s.chars().count());
                if left {
                    format!("{s}{fill}")
                } else {
                    format!("{fill}{s}")
                }
            };
            let line = |row: &[String]| -> Vec<String> {
                row.iter()
                    .enumerate()
                    .map(|(i, c)| pad(c, width[i], i == 0))
                    .collect()
            };
            let mut out = String::new();
            if format == Format::Markdown {
                for (k, row) in grid.iter().enumerate() {
                    out += &format!("| {} |\n", line(row).join(" | "));
                    if k == 0 {
                        let rule: Vec<String> = width
                            .iter()
                            .enumerate()
                            .map(|(i, w)| {
                                if i == 0 {
                                    "-".repeat(*w)
                                } else {
                                    format!("{}:", "-".repeat(w - 1))
                                }
                            })
                            .collect();
                        out += &format!("| {} |\n", rule.join(" | "));
                    }
                }
            } else {
                for row in &grid {
                    out += line(row).join("  ").trim_end();
                    out.push('\n');
                }
            }
            out
        }
        Format::Latex => {
            // The best printed value per column, bolded when there is a choice.
            let best: Vec<Option<String>> = cols
                .iter()
                .map(|c| {
                    let printed = rows.iter().map(|r| r.values[c.0] * c.4).filter(|v| v.is_finite());
                    let pick = if c.3 {
                        printed.fold(f64::INFINITY, f64::min)
                    } else {
                        printed.fold(f64::NEG_INFINITY, f64::max)
                    };
                    (rows.len() > 1 && pick.is_finite()).then(|| num(pick))
                })
                .collect();
            let mut out = format!(
                "\\begin{{tabular}}{{l{}}}\n\\toprule\nMethod",
                "c".repeat(cols.len())
            );
            for c in cols {
                out += &format!(" & {}", c.2);
            }
            out += " \\\\\n\\midrule\n";
            for r in rows {
                out += &latex_escape(&r.label);
                for (cell, b) in values(r).iter().zip(&best) {
                    if b.as_deref() == Some(cell.as_str()) {
                        out += &format!(" & \\textbf{{{cell}}}");
                    } else {
                        out += &format!(" & {cell}");
                    }
                }
                out += " \\\\\n";
                if let Some(ci) = intervals(r) {
                    for cell in ci {
                        out += &format!(" & {{\\scriptsize {cell}}}");
                    }
                    out += " \\\\\n";
                }
            }
            out += "\\bottomrule\n\\end{tabular}\n";
            out
        }
    }
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn latex_escape(s: &str) -> String {
    let mut out = String::new();
    for ch in s.chars() {
        match ch {
            '\\' => out += r"\textbackslash{}",
            '&' | '%' | '$' | '#' | '_' | '{' | '}' => {
                out.push('\\');
                out.push(ch);
            }
            '~' => out += r"\textasciitilde{}",
            '^' => out += r"\textasciicircum{}",
            _ => out.push(ch),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(label: &str, abs_rel: f64, d1: f64, ci: bool) -> Row {
        let metrics = Metrics {
            abs_rel,
            sq_rel: 0.05,
            rmse: 0.4,
            rmse_log: 0.12,
            log10: 0.04,
            silog: 10.0,
            d1,
            d2: 0.98,
            d3: 0.995,
        };
        Row {
            label: label.into(),
            set: MetricSet::Eigen,
            metrics,
            ci: ci.then_some([(0.0921, 0.0957); 9]),
        }
    }

    #[test]
    fn columns_follow_the_papers_and_decimals_apply() {
        let csv = render(&[row("p3depth", 0.1044, 0.898, false)], Format::Csv, 3);
        assert_eq!(csv, "name,abs_rel,sq_rel,rmse,rmse_log,log10,d1,d2,d3\np3depth,0.104,0.050,0.400,0.120,0.040,0.898,0.980,0.995\n");
        let md = render(&[row("a", 0.1, 0.9, true)], Format::Markdown, 4);
        let lines: Vec<&str> = md.lines().collect();
        assert!(
            lines[0].contains("A.Rel ↓") && lines[0].contains("δ<1.25³ ↑"),
            "{md}"
        );
        assert!(lines[1].starts_with("| -") && lines[1].ends_with(": |"), "{md}");
        assert!(
            lines[2].contains("0.1000") && lines[3].contains("[0.0921, 0.0957]"),
            "{md}"
        );
    }

    #[test]
    fn latex_bolds_the_best_of_each_column() {
        let tex = render(
            &[
                row("ours_v2", 0.094, 0.91, false),
                row("base", 0.101, 0.92, false),
            ],
            Format::Latex,
            3,
        );
        assert!(
            tex.starts_with("\\begin{tabular}{lcccccccc}\n\\toprule\n"),
            "{tex}"
        );
        assert!(tex.contains("ours\\_v2 & \\textbf{0.094}"), "{tex}");
        assert!(tex.contains("base & 0.101"), "{tex}");
        // Higher is better for the deltas.
        assert!(
            tex.contains("\\textbf{0.920}") && !tex.contains("\\textbf{0.910}"),
            "{tex}"
        );
        assert!(tex.trim_end().ends_with("\\bottomrule\n\\end{tabular}"), "{tex}");
        // One row: nothing to choose between, nothing bold.
        assert!(!render(&[row("a", 0.1, 0.9, true)], Format::Latex, 3).contains("textbf"));
    }
}
