//! `laxity demo`: the whole pipeline on virtual specimens, in seconds, on a fresh machine.
//!
//! Simulates the thesis protocols on the built-in virtual knee (intact and ACL-deficient, 0, 15,
//! 30, 60 and 90° of flexion; [`crate::simulate::SimConfig::default`]: non-linear response and
//! the thesis rig's sensor noise), pre-processes, fits (`best`), cross-validates (leave-5-out)
//! and predicts the Lachman test from the position-control matrix. Recovered matrices are
//! compared with the simulator's true (linear-region) compliance as Delta Norm (thesis Eq. 5.8)
//! on the identified load subspace in scaled coordinates, and against the true FE-clamped
//! compliance (what a fit that drops FE estimates). Writes the matrix JSON files, the QC
//! tables and `summary.json` to the output folder and prints its path.

use crate::error::{Error, Result};
use crate::fit::cli::{groups, parameters};
use crate::fit::{delta_norm_scaled, delta_norm_subspace, synth, FitOptions};
use crate::preprocess::QcTable;
use crate::simulate::{run_detailed, SimConfig};
use crate::spd::from_array;
use crate::validate::validate_group;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// One row of the demo summary.
#[derive(Debug, Clone, Serialize)]
pub struct DemoRow {
    /// Condition.
    pub condition: String,
    /// Flexion angle (deg).
    pub flexion_deg: f64,
    /// Tests in the group / kept by pre-processing.
    pub tests: usize,
    /// Kept tests.
    pub kept: usize,
    /// Identified rank.
    pub identified_rank: usize,
    /// Axes not identified (held fixed).
    pub not_identified: Vec<String>,
    /// Delta Norm (%) on the identified load subspace, scaled coordinates.
    pub delta_norm_subspace_pct: f64,
    /// Delta Norm (%) against the true compliance with the dropped axes held, scaled.
    pub delta_norm_clamped_pct: f64,
    /// Cross-validation mean NRMSE of translations (%).
    pub cv_nrmse_translations_pct: Option<f64>,
    /// Cross-validation mean NRMSE of rotations (%).
    pub cv_nrmse_rotations_pct: Option<f64>,
    /// Lachman prediction: maximum absolute translation error over the test (mm).
    pub lachman_max_error_mm: Option<f64>,
    /// Lachman prediction: maximum absolute rotation error over the test (deg).
    pub lachman_max_error_deg: Option<f64>,
    /// Matrix file written.
    pub matrix_file: String,
}

/// The demo's summary (`summary.json`).
#[derive(Debug, Clone, Serialize)]
pub struct DemoSummary {
    /// Simulation parameters.
    pub simulation: Vec<String>,
    /// Fit parameters.
    pub fit: Vec<String>,
    /// One row per condition and flexion angle.
    pub rows: Vec<DemoRow>,
    /// Output folder.
    pub out_dir: String,
}

/// Run the demo, writing into `out` (created if needed).
pub fn run(out: &Path, seed: u64) -> Result<DemoSummary> {
    let cfg = SimConfig {
        seed,
        ..SimConfig::default()
    };
    let sims = run_detailed(&cfg)?;
    let opts = FitOptions::default();
    let mdir = out.join("matrices");
    std::fs::create_dir_all(&mdir)
        .map_err(|e| Error::file(&mdir, format!("cannot create the output folder: {e}")))?;
    let mut rows = Vec::new();
    for sim in &sims {
        let cond = sim.dataset.subject.condition.clone();
        let mut qc_all = QcTable::default();
        for g in groups(std::slice::from_ref(&sim.dataset), None) {
            let v = validate_group(&g.tests, &opts, 5)
                .map_err(|e| e.context(format!("demo: {cond} at {} deg", g.flexion_deg)))?;
            let truth = sim
                .truth
                .iter()
                .find(|(f, _)| (f - g.flexion_deg).abs() < 0.5)
                .map(|(_, c)| from_array(c))
                .ok_or_else(|| Error::new("demo: simulator returned no truth for an angle"))?;
            let est = from_array(&v.fit.compliance);
            let clamped = synth::clamped_compliance(&truth, &v.fit.dropped_axes);
            let rec = v
                .fit
                .to_record(&g.subject, g.sources.clone(), parameters(&opts));
            let name = format!("{cond}_{:.0}deg.json", g.flexion_deg);
            let path = mdir.join(&name);
            let json = serde_json::to_string_pretty(&rec)
                .map_err(|e| Error::new(format!("cannot encode the matrix: {e}")))?;
            std::fs::write(&path, json + "\n")
                .map_err(|e| Error::file(&path, format!("cannot write: {e}")))?;
            let lach = v.force_control.iter().find(|p| p.test == "lachman");
            let max_of = |r: std::ops::Range<usize>| {
                lach.map(|p| {
                    p.bins
                        .iter()
                        .flat_map(|b| b.max_abs_error[r.clone()].to_vec())
                        .fold(0.0, f64::max)
                })
            };
            qc_all.rows.extend(v.fit.qc.rows.clone());
            rows.push(DemoRow {
                condition: cond.clone(),
                flexion_deg: g.flexion_deg,
                tests: v.fit.qc.rows.len(),
                kept: v.fit.qc.kept(),
                identified_rank: v.fit.identified_rank,
                not_identified: v.fit.dropped_axes.iter().map(|a| a.to_string()).collect(),
                delta_norm_subspace_pct: delta_norm_subspace(
                    &est,
                    &truth,
                    &v.fit.identified_directions,
                    opts.ell_mm,
                ),
                delta_norm_clamped_pct: delta_norm_scaled(&est, &clamped, opts.ell_mm),
                cv_nrmse_translations_pct: v.cv.mean_nrmse_translations_pct,
                cv_nrmse_rotations_pct: v.cv.mean_nrmse_rotations_pct,
                lachman_max_error_mm: max_of(0..3),
                lachman_max_error_deg: max_of(3..6).map(laxity_shared::units::rad_to_deg),
                matrix_file: path.display().to_string(),
            });
        }
        let qpath = out.join(format!("qc_{cond}.txt"));
        let text = format!(
            "QC of {cond} (thesis Table 5.1 layout)\n{}\n{}",
            qc_all.render_matrix(),
            qc_all.render()
        );
        std::fs::write(&qpath, text)
            .map_err(|e| Error::file(&qpath, format!("cannot write: {e}")))?;
    }
    // The HTML report of the same datasets and matrix files (`laxity report`).
    let datasets: Vec<_> = sims.iter().map(|s| s.dataset.clone()).collect();
    let files: Vec<PathBuf> = rows.iter().map(|r| PathBuf::from(&r.matrix_file)).collect();
    crate::report::write_demo(out, &datasets, &files)?;
    let summary = DemoSummary {
        simulation: cfg.parameters(),
        fit: parameters(&opts),
        rows,
        out_dir: out.display().to_string(),
    };
    let spath = out.join("summary.json");
    let json = serde_json::to_string_pretty(&summary)
        .map_err(|e| Error::new(format!("cannot encode the summary: {e}")))?;
    std::fs::write(&spath, json + "\n")
        .map_err(|e| Error::file(&spath, format!("cannot write: {e}")))?;
    Ok(summary)
}

/// The printed summary table.
pub fn render(s: &DemoSummary) -> String {
    let mut t = String::new();
    let _ = writeln!(
        t,
        "{:<14} {:>5} {:>6} {:>5} {:>9} {:>10} {:>10} {:>9} {:>9} {:>12}",
        "condition",
        "flex",
        "kept",
        "rank",
        "not id.",
        "ΔN sub %",
        "ΔN 5x5 %",
        "CV tr %",
        "CV rot %",
        "Lachman err"
    );
    let opt = |v: Option<f64>| v.map(|x| format!("{x:.2}")).unwrap_or_else(|| "-".into());
    for r in &s.rows {
        let lach = match (r.lachman_max_error_mm, r.lachman_max_error_deg) {
            (Some(a), Some(b)) => format!("{a:.2} mm/{b:.1}°"),
            _ => "-".into(),
        };
        let _ = writeln!(
            t,
            "{:<14} {:>3.0}° {:>3}/{:<2} {:>5} {:>9} {:>10.2} {:>10.2} {:>9} {:>9} {:>12}",
            r.condition,
            r.flexion_deg,
            r.kept,
            r.tests,
            r.identified_rank,
            if r.not_identified.is_empty() {
                "-".to_string()
            } else {
                r.not_identified.join(",")
            },
            r.delta_norm_subspace_pct,
            r.delta_norm_clamped_pct,
            opt(r.cv_nrmse_translations_pct),
            opt(r.cv_nrmse_rotations_pct),
            lach
        );
    }
    t.push_str(
        "ΔN sub: Delta Norm (thesis Eq. 5.8) of recovered vs true compliance on the identified load subspace, scaled coordinates (ℓ = 80 mm);\n\
         ΔN 5x5: against the true compliance with the unidentified axes held fixed; CV: leave-5-out mean NRMSE (range of the measured displacement);\n\
         Lachman err: maximum absolute error predicting the Lachman test from the position-control matrix.\n\
         The virtual knee is non-linear (toe region, stiffening) and noisy (3 N, 0.2 N·m), so ΔN measures linearisation and noise, not solver error.\n",
    );
    t
}

const USAGE: &str = "usage: laxity demo [--out DIR] [--seed N]
Simulate intact and ACL-deficient virtual knees at 0, 15, 30, 60 and 90 deg, pre-process, fit,
cross-validate and predict the Lachman test; writes matrices, QC tables and summary.json to DIR
(default laxity-demo/).
";

/// `laxity demo`.
pub fn cmd_demo(mut args: lexopt::Parser) -> Result<()> {
    use lexopt::prelude::*;
    let mut out = PathBuf::from("laxity-demo");
    let mut seed = 1u64;
    while let Some(arg) = args.next()? {
        match arg {
            Long("out") => out = args.value()?.into(),
            Long("seed") => {
                let v = args.value()?.string()?;
                seed = v
                    .parse()
                    .map_err(|_| Error::new(format!("--seed: `{v}` is not a whole number")))?;
            }
            Long("help") | Short('h') => {
                print!("{USAGE}");
                return Ok(());
            }
            _ => return Err(arg.unexpected().into()),
        }
    }
    let t0 = std::time::Instant::now();
    let s = run(&out, seed)?;
    print!("{}", render(&s));
    println!(
        "outputs (matrix JSON files, QC tables, summary.json) in {} ({:.1} s)",
        out.display(),
        t0.elapsed().as_secs_f64()
    );
    println!("report: {}", crate::report::page_path(&out).display());
    Ok(())
}
