//! What `laxity report` reads and what it derives from it with the other
//! stages' code: sessions (`*.lxs`), plain CSV (`*.csv`, with the subject given
//! on the command line) and matrix files (`*.json`); the QC table of
//! `preprocess`, the PAD of `decompose`, the Bland–Altman of `stats`.

use super::plots::{first_crossing, BlandAltmanPlot, ScatterPlot, SpringFigure, SpringLine};
use super::{curve_points, knee_label, ClinicalLevel, ClinicalNumbers, LACHMAN_FORCES_N};
use crate::csv::TestGroup;
use crate::dataset::{Dataset, MatrixRecord, Source, Subject, TestData};
use crate::decompose::{Form, Pad};
use crate::error::{Error, Result};
use crate::preprocess::QcTable;
use crate::stats::BlandAltman;
use laxity_shared::units::{nmm_to_nm, rad_to_deg, Axis, TestKind};
use std::path::Path;

/// Tests of parsed groups (CSV or session), origins naming the file and test number.
pub fn tests_of_groups(groups: &[TestGroup], path: &Path) -> Vec<TestData> {
    groups
        .iter()
        .enumerate()
        .map(|(k, g)| TestData {
            kind: g.kind,
            flexion_deg: g.flexion_deg,
            time_s: g.rows.iter().map(|r| r.time_s).collect(),
            load: g.rows.iter().map(|r| r.load).collect(),
            displacement: g.rows.iter().map(|r| r.displacement).collect(),
            origin: format!(
                "{}: test {} ({} at {} deg)",
                path.display(),
                k + 1,
                g.kind,
                g.flexion_deg
            ),
        })
        .collect()
}

/// A session file as a dataset; the provenance detail names the device.
pub fn load_session(path: &Path) -> Result<(Dataset, String)> {
    let bytes = std::fs::read(path).map_err(|e| Error::file(path, format!("cannot read: {e}")))?;
    let s = crate::session::read_session(path)?;
    let h = &s.header;
    let g = crate::inspect::test_groups(&s);
    let mut detail = format!("recorded by {}", h.host_software);
    if let Some(d) = &h.device {
        detail.push_str(&format!(
            "; device {} ({}), firmware {} {}, calibration {}, geometry {}",
            d.serial, d.board, d.firmware_version, d.firmware_hash, d.calibration_id, d.geometry_id
        ));
    }
    if !s.damage.is_clean() {
        detail.push_str("; damaged file (see `laxity inspect`)");
    }
    Ok((
        Dataset {
            subject: Subject {
                pseudonym: h.subject_pseudonym.clone(),
                side: Some(h.side),
                condition: h.condition.clone(),
            },
            tests: tests_of_groups(&g.groups, path),
            sources: vec![Source::of_file(path, &bytes)],
        },
        detail,
    ))
}

/// A plain CSV as a dataset of the given subject.
pub fn load_csv(path: &Path, subject: Subject) -> Result<Dataset> {
    let bytes = std::fs::read(path).map_err(|e| Error::file(path, format!("cannot read: {e}")))?;
    let groups = crate::csv::parse_csv(std::io::BufReader::new(&bytes[..]), path)?;
    Ok(Dataset {
        subject,
        tests: tests_of_groups(&groups, path),
        sources: vec![Source::of_file(path, &bytes)],
    })
}

/// The QC table of the pre-processing, one row per input test.
pub fn qc_table(rows: &[(String, QcTable)]) -> super::html::Table {
    use super::html::Cell;
    let mut out = Vec::new();
    for (knee, qc) in rows {
        for r in &qc.rows {
            out.push(vec![
                Cell::text(knee),
                Cell::text(&r.test),
                Cell::num(super::svg::fmt_short(r.flexion_deg)),
                if r.kept {
                    Cell::text("kept")
                } else {
                    Cell::flag("rejected")
                },
                if r.reason.is_empty() {
                    Cell::muted("–")
                } else {
                    Cell::text(&r.reason)
                },
                match r.r2 {
                    Some(v) => Cell::num(format!("{v:.3}")),
                    None => Cell::muted("–"),
                },
                Cell::num(r.frames.to_string()),
                match r.window {
                    Some((a, b)) => Cell::num(format!("{a}–{b}")),
                    None => Cell::muted("–"),
                },
                Cell::code(&r.origin),
            ]);
        }
    }
    super::html::Table {
        caption: "Pre-processing QC (thesis Table 5.1 checks)".into(),
        header: vec![
            "knee".into(),
            "test".into(),
            "flexion (deg)".into(),
            "verdict".into(),
            "reason".into(),
            "R² (linearity)".into(),
            "frames".into(),
            "start–peak frame".into(),
            "origin".into(),
        ],
        rows: out,
        notes: vec![],
    }
}

/// The springs of a compliance-form PAD in display units (deg/(N·m), mm/N,
/// mm/deg). Springs with zero compliance (rigid, no axis) are left out.
pub fn spring_figure(
    pad: &Pad,
    id: &str,
    title: &str,
    side: Option<laxity_shared::units::Side>,
) -> Option<SpringFigure> {
    if pad.form != Form::Compliance {
        return None;
    }
    let mut springs = Vec::new();
    for (k, s) in pad.screw.iter().enumerate() {
        let Some(p) = s.position_mm else { continue };
        springs.push(SpringLine {
            label: format!("R{}{}", k + 1, if s.unique { "" } else { "*" }),
            rotational: true,
            direction: s.direction,
            position_mm: p,
            pitch_mm_per_deg: s.pitch.map(|h| h / rad_to_deg(1.0)),
            // rad/(N·mm) → deg/(N·m).
            compliance: rad_to_deg(s.value) / nmm_to_nm(1.0),
            compliance_unit: "deg/(N·m)".into(),
        });
    }
    for (k, s) in pad.plain.iter().enumerate() {
        if !(s.value > 0.0) {
            continue;
        }
        springs.push(SpringLine {
            label: format!("T{}{}", k + 1, if s.unique { "" } else { "*" }),
            rotational: false,
            direction: s.direction,
            position_mm: [0.0; 3],
            pitch_mm_per_deg: None,
            compliance: s.value,
            compliance_unit: "mm/N".into(),
        });
    }
    Some(SpringFigure {
        id: id.into(),
        title: title.into(),
        side,
        springs,
    })
}

/// ATT (mm, from the first sample) where a Lachman test first reaches each cue.
pub fn lachman_att(t: &TestData) -> Vec<Option<f64>> {
    let pts = curve_points(t, Axis::AP);
    LACHMAN_FORCES_N
        .iter()
        .map(|&f| first_crossing(&pts, f))
        .collect()
}

/// Clinical numbers per flexion angle from the Lachman tests: the intact (or
/// else the left) knee is the reference, SSD = other − reference.
pub fn clinical_from_datasets(datasets: &[Dataset]) -> Vec<ClinicalNumbers> {
    let mut flexions: Vec<i64> = datasets
        .iter()
        .flat_map(|d| &d.tests)
        .filter(|t| t.kind == TestKind::Lachman)
        .map(|t| (t.flexion_deg * 10.0).round() as i64)
        .collect();
    flexions.sort();
    flexions.dedup();
    let mut out = Vec::new();
    for f10 in flexions {
        // First Lachman test of each dataset at this angle.
        let mut knees: Vec<(&Dataset, &TestData)> = datasets
            .iter()
            .filter_map(|d| {
                d.tests
                    .iter()
                    .find(|t| {
                        t.kind == TestKind::Lachman && (t.flexion_deg * 10.0).round() as i64 == f10
                    })
                    .map(|t| (d, t))
            })
            .collect();
        knees.sort_by_key(|(d, _)| {
            (
                d.subject.condition != "intact",
                d.subject.side.map(|s| s.name()).unwrap_or("~"),
            )
        });
        let several = {
            let mut p: Vec<&str> = knees
                .iter()
                .map(|(d, _)| d.subject.pseudonym.as_str())
                .collect();
            p.sort();
            p.dedup();
            p.len() > 1
        };
        let reference = knees.first();
        let other = knees.get(1);
        let att_r = reference.map(|(_, t)| lachman_att(t)).unwrap_or_default();
        let att_o = other.map(|(_, t)| lachman_att(t)).unwrap_or_default();
        out.push(ClinicalNumbers {
            flexion_deg: f10 as f64 / 10.0,
            reference_label: reference
                .map(|(d, _)| knee_label(d, several))
                .unwrap_or_default(),
            other_label: other
                .map(|(d, _)| knee_label(d, several))
                .unwrap_or_else(|| "other knee (not in the inputs)".into()),
            levels: LACHMAN_FORCES_N
                .iter()
                .enumerate()
                .map(|(i, &f)| ClinicalLevel {
                    force_n: f,
                    att_reference_mm: att_r.get(i).copied().flatten(),
                    att_other_mm: att_o.get(i).copied().flatten(),
                })
                .collect(),
            extra: vec![],
        });
    }
    out
}

/// The matrix's prediction of a Lachman test's ATT, `ΔX_AP = Σ_j C[AP][j] ΔF_j`
/// about the first sample, paired with the measured ATT (mm).
pub fn lachman_prediction(t: &TestData, rec: &MatrixRecord) -> Vec<(f64, f64)> {
    let (Some(f0), Some(x0)) = (t.load.first(), t.displacement.first()) else {
        return Vec::new();
    };
    let ap = Axis::AP.index();
    t.load
        .iter()
        .zip(&t.displacement)
        .map(|(f, x)| {
            let pred: f64 = (0..6).map(|j| rec.compliance[ap][j] * (f[j] - f0[j])).sum();
            (x[ap] - x0[ap], pred)
        })
        .collect()
}

/// NRMSE (%) of predictions against measurements: RMSE / (max − min of the measured).
pub fn nrmse_percent(pairs: &[(f64, f64)]) -> Option<f64> {
    let (lo, hi) = super::svg::extent(pairs.iter().map(|p| p.0))?;
    if !(hi > lo) {
        return None;
    }
    let mse = pairs.iter().map(|(m, p)| (p - m).powi(2)).sum::<f64>() / pairs.len() as f64;
    Some(mse.sqrt() / (hi - lo) * 100.0)
}

/// The Bland–Altman plot of a `stats::bland_altman` result (x = reference value).
pub fn bland_altman_plot(
    ba: &BlandAltman,
    id: &str,
    title: &str,
    x_label: &str,
    y_label: &str,
) -> BlandAltmanPlot {
    BlandAltmanPlot {
        id: id.into(),
        title: title.into(),
        x_label: x_label.into(),
        y_label: y_label.into(),
        points: ba.points.clone(),
        bias: (ba.median_bias, "median".into()),
        band: Some((ba.p40, ba.p60, "40th–60th pct".into())),
        limits: (ba.loa_low, ba.loa_high, "2.5th/97.5th pct".into()),
    }
}

/// Scatter of `(measured, predicted)` pairs with their NRMSE.
pub fn prediction_scatter(
    pairs: Vec<(f64, f64)>,
    id: &str,
    title: &str,
    what: &str,
    unit: &str,
) -> ScatterPlot {
    ScatterPlot {
        id: id.into(),
        title: title.into(),
        x_label: format!("measured {what} ({unit})"),
        y_label: format!("predicted {what} ({unit})"),
        nrmse_percent: nrmse_percent(&pairs),
        points: pairs,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nrmse_of_hand_data() {
        // measured 0..4 (range 4), errors +1, −1, +1, −1, +1: RMSE 1 → 25 %.
        let pairs: Vec<(f64, f64)> = (0..5)
            .map(|i| (i as f64, i as f64 + if i % 2 == 0 { 1.0 } else { -1.0 }))
            .collect();
        assert!((nrmse_percent(&pairs).unwrap() - 25.0).abs() < 1e-12);
        assert_eq!(nrmse_percent(&[(1.0, 2.0)]), None);
    }

    #[test]
    fn lachman_prediction_of_an_exact_linear_knee_is_exact() {
        let mut rec_c = [[0.0; 6]; 6];
        rec_c[0][0] = 0.05;
        rec_c[0][4] = 1e-4;
        let load: Vec<[f64; 6]> = (0..10)
            .map(|i| [i as f64 * 10.0, 0.0, 0.0, 0.0, i as f64 * 100.0, 0.0])
            .collect();
        let displacement: Vec<[f64; 6]> = load
            .iter()
            .map(|f| [2.0 + 0.05 * f[0] + 1e-4 * f[4], 0.0, 0.0, 0.0, 0.0, 0.0])
            .collect();
        let t = TestData {
            kind: TestKind::Lachman,
            flexion_deg: 30.0,
            time_s: (0..10).map(|i| i as f64).collect(),
            load,
            displacement,
            origin: String::new(),
        };
        let rec = MatrixRecord {
            compliance: rec_c,
            stiffness: None,
            units: crate::dataset::Units::default(),
            flexion_deg: 30.0,
            condition: "intact".into(),
            subject: Subject::default(),
            method: "x".into(),
            identified_rank: 1,
            identified_directions: vec![],
            identified: [[true; 6]; 6],
            standard_error: [[None; 6]; 6],
            provenance: crate::dataset::Provenance::default(),
            notes: vec![],
        };
        for (m, p) in lachman_prediction(&t, &rec) {
            assert!((m - p).abs() < 1e-12);
        }
        // ATT at 67 N: 0.05 × 67 + 1e-4 × 670 = 3.417 mm (from the first sample).
        let att = lachman_att(&t);
        assert!((att[0].unwrap() - 3.417).abs() < 1e-9);
        assert_eq!(att[2], None, "134 N is never reached");
    }
}
