//! Inputs of `laxity fit` / `laxity validate` (sessions or plain CSV files) and the `fit`
//! command.

use crate::csv::{read_csv, TestGroup};
use crate::dataset::{Dataset, Source, Subject, TestData};
use crate::error::{Error, Result};
use crate::fit::{fit_group, FitOptions, FitResult, Method};
use crate::session;
use std::path::{Path, PathBuf};

/// Load one input: a session file (recognised by its magic bytes) or a plain CSV.
/// `condition` labels a CSV (which carries none); for a session it must match the header.
pub fn load_input(path: &Path, condition: Option<&str>) -> Result<Dataset> {
    let bytes = std::fs::read(path).map_err(|e| Error::file(path, format!("cannot read: {e}")))?;
    let source = Source::of_file(path, &bytes);
    let to_tests = |groups: Vec<TestGroup>| crate::csv::tests_of_groups(&groups, path);
    if bytes.starts_with(&session::MAGIC) {
        let s = session::read_session(path)?;
        if let Some(c) = condition {
            if !c.eq_ignore_ascii_case(&s.header.condition) {
                return Err(Error::file(
                    path,
                    format!(
                        "session condition is `{}`, not `{c}` (--condition)",
                        s.header.condition
                    ),
                ));
            }
        }
        let g = crate::inspect::test_groups(&s);
        Ok(Dataset {
            subject: Subject {
                pseudonym: s.header.subject_pseudonym.clone(),
                side: Some(s.header.side),
                condition: s.header.condition.clone(),
            },
            tests: to_tests(g.groups),
            sources: vec![source],
        })
    } else {
        let groups = read_csv(path)?;
        Ok(Dataset {
            subject: Subject {
                pseudonym: String::new(),
                side: None,
                condition: condition.unwrap_or("unspecified").to_string(),
            },
            tests: to_tests(groups),
            sources: vec![source],
        })
    }
}

/// Tests of one fit group: condition and flexion angle, with their sources.
#[derive(Debug, Clone)]
pub struct Group {
    /// Subject (condition) of the group.
    pub subject: Subject,
    /// Flexion angle (deg).
    pub flexion_deg: f64,
    /// The tests.
    pub tests: Vec<TestData>,
    /// Inputs that contributed.
    pub sources: Vec<Source>,
}

/// Split datasets into groups of one condition and one flexion angle (within 0.5 deg),
/// optionally only the angle `flexion`.
pub fn groups(datasets: &[Dataset], flexion: Option<f64>) -> Vec<Group> {
    let mut out: Vec<Group> = Vec::new();
    for d in datasets {
        for t in &d.tests {
            if let Some(f) = flexion {
                if (t.flexion_deg - f).abs() > 0.5 {
                    continue;
                }
            }
            let g = out.iter_mut().find(|g| {
                g.subject.condition == d.subject.condition
                    && (g.flexion_deg - t.flexion_deg).abs() <= 0.5
            });
            let g = match g {
                Some(g) => g,
                None => {
                    out.push(Group {
                        subject: d.subject.clone(),
                        flexion_deg: t.flexion_deg,
                        tests: vec![],
                        sources: vec![],
                    });
                    out.last_mut().expect("just pushed")
                }
            };
            g.tests.push(t.clone());
            for s in &d.sources {
                if !g.sources.contains(s) {
                    g.sources.push(s.clone());
                }
            }
        }
    }
    out
}

/// Options shared by `fit` and `validate`.
pub struct Common {
    /// Inputs.
    pub inputs: Vec<PathBuf>,
    /// Fit options.
    pub opts: FitOptions,
    /// Only this flexion angle.
    pub flexion: Option<f64>,
    /// Condition label / filter.
    pub condition: Option<String>,
    /// Output file.
    pub out: Option<PathBuf>,
    /// JSON on stdout.
    pub json: bool,
}

/// Parse `INPUT... [--method M] [--flexion DEG] [--condition C] [--ell MM] [--out FILE] [--json]`.
pub fn parse_common(mut args: lexopt::Parser, usage: &str) -> Result<Option<Common>> {
    use lexopt::prelude::*;
    let mut c = Common {
        inputs: vec![],
        opts: FitOptions::default(),
        flexion: None,
        condition: None,
        out: None,
        json: false,
    };
    let mut method: Option<String> = None;
    let mut epicondylar_mm: Option<f64> = None;
    while let Some(arg) = args.next()? {
        match arg {
            Long("method") => method = Some(args.value()?.string()?),
            Long("flexion") => {
                let v = args.value()?.string()?;
                c.flexion = Some(v.parse::<f64>().ok().filter(|f| f.is_finite()).ok_or_else(
                    || Error::new(format!("--flexion: `{v}` is not an angle in degrees")),
                )?);
            }
            Long("ell") => {
                let v = args.value()?.string()?;
                c.opts.ell_mm = v
                    .parse::<f64>()
                    .ok()
                    .filter(|f| *f > 0.0 && f.is_finite())
                    .ok_or_else(|| Error::new(format!("--ell: `{v}` is not a length in mm")))?;
                c.opts.preprocess.ell_mm = c.opts.ell_mm;
            }
            Long("epicondylar") => {
                let v = args.value()?.string()?;
                epicondylar_mm = Some(
                    v.parse::<f64>()
                        .ok()
                        .filter(|f| *f > 0.0 && f.is_finite())
                        .ok_or_else(|| {
                            Error::new(format!("--epicondylar: `{v}` is not a length in mm"))
                        })?,
                );
            }
            Long("condition") => c.condition = Some(args.value()?.string()?),
            Long("out") => c.out = Some(args.value()?.into()),
            Long("json") => c.json = true,
            Long("help") | Short('h') => {
                print!("{usage}");
                return Ok(None);
            }
            Value(v) => c.inputs.push(v.into()),
            _ => return Err(arg.unexpected().into()),
        }
    }
    if epicondylar_mm.is_some() && method.as_deref() != Some("ch5-cholesky-anatomical") {
        return Err(Error::new(
            "--epicondylar: the inter-epicondylar distance is the weight of --method ch5-cholesky-anatomical only",
        ));
    }
    if let Some(m) = method {
        // The anatomical weight is the inter-epicondylar distance (thesis Ch. 5), by default
        // the characteristic length.
        let w = epicondylar_mm.unwrap_or(c.opts.ell_mm);
        c.opts.method = Method::parse(&m, w).ok_or_else(|| {
            Error::new(format!(
                "--method: unknown method `{m}` (ch4-qr, ch5-cholesky, ch5-cholesky-anatomical, j1, best)"
            ))
        })?;
    }
    if c.inputs.is_empty() {
        return Err(Error::new(format!("no input files\n{usage}")));
    }
    Ok(Some(c))
}

/// Load every input and group them; errors if nothing is left.
pub fn load_groups(c: &Common) -> Result<Vec<Group>> {
    let mut ds = Vec::new();
    for p in &c.inputs {
        ds.push(load_input(p, c.condition.as_deref())?);
    }
    let g = groups(&ds, c.flexion);
    if g.is_empty() {
        return Err(Error::new(match c.flexion {
            Some(f) => format!("no test at {f} deg of flexion in the inputs"),
            None => "the inputs hold no labelled test".into(),
        }));
    }
    Ok(g)
}

const FIT_USAGE: &str =
    "usage: laxity fit INPUT... [--method ch4-qr|ch5-cholesky|ch5-cholesky-anatomical|j1|best]
                  [--flexion DEG] [--condition C] [--ell MM] [--epicondylar MM]
                  [--out FILE] [--json]
INPUT is a session file or a plain CSV. One matrix per condition and flexion angle.
--ell MM is the characteristic length of the scaled coordinates (default 80 mm); --epicondylar MM
the inter-epicondylar distance weighting ch5-cholesky-anatomical (default: --ell).
--out FILE writes the matrix JSON (with several groups: FILE_<condition>_<angle>deg.json).
";

/// The parameters recorded in the provenance of a matrix file.
pub fn parameters(opts: &FitOptions) -> Vec<String> {
    vec![
        format!("method={}", opts.method.name()),
        format!("ell_mm={}", opts.ell_mm),
        format!("rank_tol={}", opts.rank_tol),
        format!("pd_floor={}", opts.pd_floor),
        format!("center_tests={}", opts.center_tests),
        format!("statistical_weights={}", opts.statistical_weights),
        format!("start_threshold_mm={}", opts.preprocess.start_threshold_mm),
        format!("start_threshold_n={}", opts.preprocess.start_threshold_n),
        format!("min_r2={}", opts.preprocess.min_r2),
        format!("samples={}", opts.preprocess.samples),
    ]
}

/// Human-readable report of one fit.
pub fn render_fit(g: &Group, r: &FitResult) -> String {
    let mut s = format!(
        "== {} at {:.1} deg of flexion: {} tests, {} kept, method {}\n",
        g.subject.condition,
        g.flexion_deg,
        r.qc.rows.len(),
        r.qc.kept(),
        r.method
    );
    s.push_str(&r.qc.render());
    s.push_str(&format!(
        "identified rank {} of 6 (excitation singular values, RMS in {}: {})\n",
        r.identified_rank,
        r.singular_value_unit,
        r.singular_values
            .iter()
            .map(|v| format!("{v:.3}"))
            .collect::<Vec<_>>()
            .join(", ")
    ));
    for a in &r.dropped_axes {
        s.push_str(&format!(
            "{a} direction: not identified (never moved by the tests)\n"
        ));
    }
    s.push_str("compliance (internal units; ± = standard error):\n");
    s.push_str(&r.render());
    for n in &r.notes {
        s.push_str(&format!("note: {n}\n"));
    }
    for w in &r.warnings {
        s.push_str(&format!("warning: {w}\n"));
    }
    s
}

fn out_path(base: &Path, g: &Group, many: bool) -> PathBuf {
    if !many {
        return base.to_path_buf();
    }
    let stem = base
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "matrix".into());
    let name = format!(
        "{stem}_{}_{}deg.json",
        g.subject.condition.replace(['/', ' '], "_"),
        g.flexion_deg.round() as i64
    );
    base.with_file_name(name)
}

/// `laxity fit`.
pub fn cmd_fit(args: lexopt::Parser) -> Result<()> {
    let Some(c) = parse_common(args, FIT_USAGE)? else {
        return Ok(());
    };
    let groups = load_groups(&c)?;
    let many = groups.len() > 1;
    let mut records = Vec::new();
    for g in &groups {
        let r = fit_group(&g.tests, &c.opts)
            .map_err(|e| e.context(format!("{} at {} deg", g.subject.condition, g.flexion_deg)))?;
        let rec = r.to_record(&g.subject, g.sources.clone(), parameters(&c.opts));
        if let Some(base) = &c.out {
            let p = out_path(base, g, many);
            let json = serde_json::to_string_pretty(&rec)
                .map_err(|e| Error::new(format!("cannot encode the matrix: {e}")))?;
            std::fs::write(&p, json + "\n")
                .map_err(|e| Error::file(&p, format!("cannot write: {e}")))?;
            if !c.json {
                println!("wrote {}", p.display());
            }
        }
        if !c.json {
            print!("{}", render_fit(g, &r));
        }
        records.push(rec);
    }
    if c.json {
        let v = if records.len() == 1 {
            serde_json::to_string_pretty(&records[0])
        } else {
            serde_json::to_string_pretty(&records)
        }
        .map_err(|e| Error::new(format!("cannot encode JSON: {e}")))?;
        println!("{v}");
    }
    Ok(())
}
