//! The sweep's summary: each method's spread over the jobs, for each value of each swept field, and rank
//! correlations of the errors with the fields and with what the seeds drew for the cells.

use std::fmt::Write as _;

use millpose_core::correct::MethodName;
use millpose_core::io::sweep::{
    Failure, MethodSpread, ParameterEffect, ParameterGroup, RankCorrelation, SUMMARY_FORMAT, Spread,
    SweepSummary,
};
use millpose_core::stats::quantile_linear;

use super::table::{Cell, Table};

/// Fields with more distinct values than this are summarised by quartile.
const MAX_GROUPS: usize = 8;

/// The spread of `values` (`None` for none).
pub fn spread(values: &[f64]) -> Option<Spread> {
    let mut sorted: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if sorted.is_empty() {
        return None;
    }
    sorted.sort_by(f64::total_cmp);
    Some(Spread {
        median: quantile_linear(&sorted, 0.5),
        p05: quantile_linear(&sorted, 0.05),
        p95: quantile_linear(&sorted, 0.95),
        n: sorted.len(),
    })
}

/// The numbers of column `name` in the rows `rows` (NaN where a cell has none).
fn numbers(table: &Table, name: &str, rows: &[usize]) -> Vec<f64> {
    match table.column(name) {
        Some(c) => rows.iter().map(|&r| table.rows[r][c].number().unwrap_or(f64::NAN)).collect(),
        None => vec![f64::NAN; rows.len()],
    }
}

fn method_spreads(table: &Table, rows: &[usize]) -> Vec<MethodSpread> {
    (table.methods.iter())
        .map(|&m| {
            let of = |figure: &str| spread(&numbers(table, &format!("{m}_{figure}"), rows));
            let lm = m == MethodName::Lm;
            MethodSpread {
                method: m,
                et_mm: of("et_mm"),
                er_deg: of("er_deg"),
                gain_et_pct: if lm { None } else { of("gain_et_pct") },
                gain_er_pct: if lm { None } else { of("gain_er_pct") },
            }
        })
        .collect()
}

/// The groups of rows by the value of `parameter`: each value (exactly), or for more than [`MAX_GROUPS`]
/// numeric values, the quartiles.
fn groups(table: &Table, parameter: &str, rows: &[usize]) -> Vec<(String, Vec<usize>)> {
    let Some(c) = table.column(parameter) else { return Vec::new() };
    let values: Option<Vec<(f64, usize)>> =
        rows.iter().map(|&r| table.rows[r][c].number().map(|x| (x, r))).collect();
    let Some(mut values) = values else {
        // Text (or some cells empty): one group per distinct cell, in the order they first come.
        let mut groups: Vec<(String, Vec<usize>)> = Vec::new();
        let mut at = std::collections::HashMap::new();
        for &r in rows {
            let label = match &table.rows[r][c] {
                Cell::Empty => "(none)".to_string(),
                Cell::Int(i) => i.to_string(),
                Cell::Float(x) => x.to_string(),
                Cell::Text(s) => s.clone(),
            };
            let k = *at.entry(label.clone()).or_insert_with(|| {
                groups.push((label, Vec::new()));
                groups.len() - 1
            });
            groups[k].1.push(r);
        }
        return groups;
    };
    values.sort_by(|a, b| a.0.total_cmp(&b.0));
    let distinct = values.windows(2).filter(|w| w[0].0 != w[1].0).count() + usize::from(!values.is_empty());
    if distinct <= MAX_GROUPS {
        let mut groups: Vec<(String, Vec<usize>)> = Vec::new();
        let mut last = None;
        for (x, r) in values {
            if last != Some(x) {
                groups.push((x.to_string(), Vec::new()));
                last = Some(x);
            }
            if let Some(g) = groups.last_mut() {
                g.1.push(r);
            }
        }
        return groups;
    }
    let n = values.len();
    (0..4)
        .map(|q| {
            let part = &values[q * n / 4..(q + 1) * n / 4];
            let (lo, hi) = (part.first().map_or(0.0, |v| v.0), part.last().map_or(0.0, |v| v.0));
            (format!("[{}, {}]", round_sig(lo), round_sig(hi)), part.iter().map(|v| v.1).collect())
        })
        .collect()
}

/// `x` to 4 significant digits (labels).
fn round_sig(x: f64) -> f64 {
    if x == 0.0 || !x.is_finite() {
        return x;
    }
    let scale = 10f64.powi(3 - x.abs().log10().floor() as i32);
    (x * scale).round() / scale
}

/// Ranks of `values` (1-based, ties averaged).
fn ranks(values: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let mut ranks = vec![0.0; values.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && values[order[j + 1]] == values[order[i]] {
            j += 1;
        }
        let rank = (i + j) as f64 / 2.0 + 1.0;
        for &k in &order[i..=j] {
            ranks[k] = rank;
        }
        i = j + 1;
    }
    ranks
}

/// Spearman's rho of the pairs where both are numbers (`None` for fewer than 3 or a constant side).
pub fn spearman(x: &[f64], y: &[f64]) -> Option<f64> {
    let (x, y): (Vec<f64>, Vec<f64>) =
        x.iter().zip(y).filter(|(a, b)| a.is_finite() && b.is_finite()).map(|(a, b)| (*a, *b)).unzip();
    if x.len() < 3 {
        return None;
    }
    let (rx, ry) = (ranks(&x), ranks(&y));
    let mean = (x.len() as f64 + 1.0) / 2.0;
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in rx.iter().zip(&ry) {
        sxy += (a - mean) * (b - mean);
        sxx += (a - mean) * (a - mean);
        syy += (b - mean) * (b - mean);
    }
    (sxx > 0.0 && syy > 0.0).then(|| sxy / (sxx * syy).sqrt())
}

/// The summary of `table` for the sweep `name`.
pub fn summarise(name: &str, table: &Table) -> SweepSummary {
    let status = table.column("status").unwrap_or(2);
    let error = table.column("error").unwrap_or(3);
    let text = |r: usize, c: usize| match &table.rows[r][c] {
        Cell::Text(s) => s.clone(),
        _ => String::new(),
    };
    let ok: Vec<usize> = (0..table.rows.len()).filter(|&r| text(r, status) == "ok").collect();
    let failures: Vec<Failure> = (0..table.rows.len())
        .filter(|&r| text(r, status) != "ok")
        .map(|r| Failure {
            job_id: text(r, 0),
            error: if text(r, status) == "missing" {
                "missing: never recorded".into()
            } else {
                text(r, error)
            },
        })
        .collect();
    // A field with one value in every job (a `[set]` field) shows no effect.
    let varied = |c: &String| {
        let k = table.column(c);
        let first = k.and_then(|k| ok.first().map(|&r| &table.rows[r][k]));
        k.is_some_and(|k| ok.iter().any(|&r| Some(&table.rows[r][k]) != first))
    };
    let parameters = (table.parameters.iter())
        .filter(|p| varied(p))
        .map(|p| ParameterEffect {
            parameter: p.clone(),
            groups: (groups(table, p, &ok).into_iter())
                .map(|(label, rows)| ParameterGroup {
                    label,
                    jobs: rows.len(),
                    methods: method_spreads(table, &rows),
                })
                .collect(),
        })
        .collect();
    let drawn = table.columns.iter().filter(|c| c.starts_with("drawn_"));
    let rank_correlations = (table.parameters.iter().filter(|p| varied(p)).chain(drawn))
        .filter(|c| {
            ok.iter()
                .filter(|&&r| table.column(c).is_some_and(|k| table.rows[r][k].number().is_some()))
                .count()
                >= 3
        })
        .map(|c| RankCorrelation {
            column: c.clone(),
            et_mm: (table.methods.iter())
                .map(|&m| (m, spearman(&numbers(table, c, &ok), &numbers(table, &format!("{m}_et_mm"), &ok))))
                .collect(),
        })
        .collect();
    let missing = (0..table.rows.len()).filter(|&r| text(r, status) == "missing").count();
    SweepSummary {
        format: millpose_core::io::format_tag(SUMMARY_FORMAT),
        sweep: name.to_string(),
        jobs: table.rows.len(),
        ok: ok.len(),
        failed: table.rows.len() - ok.len() - missing,
        missing,
        failures,
        methods: method_spreads(table, &ok),
        parameters,
        rank_correlations,
        files: Vec::new(),
    }
}

fn shown(s: &Option<Spread>, digits: usize) -> String {
    match s {
        Some(s) => format!("{:.digits$} [{:.digits$}, {:.digits$}]", s.median, s.p05, s.p95),
        None => "-".to_string(),
    }
}

/// The summary as Markdown (what `sweep collect` prints and writes as `summary.md`).
pub fn markdown(summary: &SweepSummary) -> String {
    let mut t = String::new();
    let _ = writeln!(
        t,
        "# Sweep {}: {} jobs, {} ran, {} failed, {} missing\n",
        summary.sweep, summary.jobs, summary.ok, summary.failed, summary.missing
    );
    let _ =
        writeln!(t, "Median [5 %, 95 %] over the jobs that ran; gains are the reduction from LM's error.\n");
    let _ = writeln!(t, "| method | E_T mm | E_R deg | gain E_T % | gain E_R % |\n|---|---|---|---|---|");
    for m in &summary.methods {
        let _ = writeln!(
            t,
            "| {} | {} | {} | {} | {} |",
            m.method,
            shown(&m.et_mm, 3),
            shown(&m.er_deg, 4),
            shown(&m.gain_et_pct, 1),
            shown(&m.gain_er_pct, 1)
        );
    }
    for p in &summary.parameters {
        let _ = writeln!(t, "\n## E_T (mm) and its gain (%) by {}\n", p.parameter);
        let methods: Vec<&MethodSpread> =
            p.groups.first().map(|g| g.methods.iter().collect()).unwrap_or_default();
        let mut header = format!("| {} | jobs |", p.parameter);
        for m in &methods {
            header.push_str(&format!(" {} E_T |", m.method));
            if m.method != MethodName::Lm {
                header.push_str(&format!(" {} gain |", m.method));
            }
        }
        let columns = header.matches('|').count() - 1;
        let _ = writeln!(t, "{header}\n|{}", "---|".repeat(columns));
        for g in &p.groups {
            let mut line = format!("| {} | {} |", g.label, g.jobs);
            for m in &g.methods {
                line.push_str(&format!(" {} |", shown(&m.et_mm, 3)));
                if m.method != MethodName::Lm {
                    line.push_str(&format!(" {} |", shown(&m.gain_et_pct, 1)));
                }
            }
            let _ = writeln!(t, "{line}");
        }
    }
    if !summary.rank_correlations.is_empty() {
        let methods: Vec<MethodName> = summary.rank_correlations[0].et_mm.iter().map(|(m, _)| *m).collect();
        let _ = writeln!(t, "\n## Spearman rank correlation of each method's E_T with\n");
        let header: String = methods.iter().map(|m| format!(" {m} |")).collect();
        let _ = writeln!(t, "| column |{header}\n|---|{}", "---|".repeat(methods.len()));
        for c in &summary.rank_correlations {
            let cells: String = c
                .et_mm
                .iter()
                .map(|(_, r)| r.map_or(" - |".to_string(), |r| format!(" {r:+.2} |")))
                .collect();
            let _ = writeln!(t, "| {} |{cells}", c.column);
        }
    }
    if !summary.failures.is_empty() {
        let _ = writeln!(t, "\n## Jobs that did not run\n");
        for f in &summary.failures {
            let _ =
                writeln!(t, "- {}: {}", f.job_id, millpose_core::limits::capped(&f.error).replace('\n', " "));
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spreads_are_numpys_quantiles() {
        let s = spread(&[4.0, 1.0, 3.0, 2.0, f64::NAN]).unwrap();
        assert_eq!((s.median, s.n), (2.5, 4));
        assert!((s.p05 - 1.15).abs() < 1e-12 && (s.p95 - 3.85).abs() < 1e-12);
        assert!(spread(&[]).is_none());
    }

    #[test]
    fn spearman_ranks_with_ties() {
        assert_eq!(spearman(&[1.0, 2.0, 3.0, 4.0], &[10.0, 20.0, 30.0, 40.0]), Some(1.0));
        assert_eq!(spearman(&[1.0, 2.0, 3.0, 4.0], &[4.0, 3.0, 2.0, 1.0]), Some(-1.0));
        assert_eq!(spearman(&[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0]), None);
        // scipy.stats.spearmanr([1, 2, 2, 3], [1, 3, 2, 4]) = 0.9486832980505139
        let rho = spearman(&[1.0, 2.0, 2.0, 3.0], &[1.0, 3.0, 2.0, 4.0]).unwrap();
        assert!((rho - 0.948_683_298_050_513_9).abs() < 1e-12, "{rho}");
    }
}
