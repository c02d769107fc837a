//! Personalisation benchmark: error of the personalised matrix against the known
//! truth of simulated specimens, per estimator and direction class, plus the
//! time per personalisation. `cargo bench -p laxity-host --bench personalise`
//! (`-- --specimens N --sigma S --seed K` to change the defaults).

use laxity_host::personalise::sim::{
    format_table, random_specimen, simulate, BenchConfig, Noise, Rng, TestSet,
};
use laxity_host::personalise::{collect, personalise, Estimator, Options};
use laxity_host::population::PopulationModel;
use std::time::Instant;

fn main() {
    let mut specimens = 100;
    let mut sigma = 0.3;
    let mut seed = 20261212u64;
    let mut flexion = 30.0;
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    while i < args.len() {
        let v = args.get(i + 1).cloned().unwrap_or_default();
        match args[i].as_str() {
            "--specimens" => specimens = v.parse().expect("--specimens N"),
            "--sigma" => sigma = v.parse().expect("--sigma S"),
            "--seed" => seed = v.parse().expect("--seed K"),
            "--flexion" => flexion = v.parse().expect("--flexion DEG"),
            _ => {
                i += 1;
                continue;
            }
        }
        i += 2;
    }
    let model = PopulationModel::shipped().expect("shipped population");
    let prior = model.prior("intact", flexion).expect("prior").compliance;
    let cfg = BenchConfig {
        specimens,
        sigma,
        seed,
        prior,
        flexion_deg: flexion,
        noise: Noise::default(),
    };
    let t0 = Instant::now();
    let rows = laxity_host::personalise::benchmark(&cfg).expect("benchmark");
    let el = t0.elapsed();
    println!(
        "personalisation benchmark: prior = shipped population, intact at {flexion} deg; {specimens} specimens per test set, sigma = {sigma} (log scale), seed {seed}; errors are Frobenius norms in scaled coordinates (l = 80 mm), mean over specimens\n"
    );
    print!("{}", format_table(&rows));
    println!("\nbenchmark wall time {:.2} s", el.as_secs_f64());
    // Timing of one personalisation (both tests, 2000 samples).
    let mut rng = Rng::new(1);
    let truth = random_specimen(&prior, sigma, &mut rng);
    let tests = simulate(&truth, TestSet::Both, &Noise::default(), flexion, &mut rng);
    for est in Estimator::ALL {
        let opts = Options {
            estimator: est,
            ..Options::default()
        };
        let reps = 200;
        let t0 = Instant::now();
        for _ in 0..reps {
            let (c, _) = collect(&tests, opts.ell_mm).expect("collect");
            std::hint::black_box(personalise(&prior, &c, None, &opts).expect("personalise"));
        }
        println!(
            "{:<17} {:.1} us per personalisation (2000 samples, collect + fit)",
            est.name(),
            t0.elapsed().as_secs_f64() * 1e6 / reps as f64
        );
    }
}
