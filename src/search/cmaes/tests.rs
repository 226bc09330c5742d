use super::*;

fn sphere_at(c: f64) -> impl Fn(&[f64]) -> f64 + Sync {
    move |x| x.iter().map(|v| (v - c).powi(2)).sum()
}

/// Rosenbrock on 4x − 2, so its optimum (all ones) sits at x = 0.75, inside [0, 1].
fn rosen_scaled(x: &[f64]) -> f64 {
    let z: Vec<f64> = x.iter().map(|v| 4.0 * v - 2.0).collect();
    z.windows(2)
        .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
        .sum()
}

/// Iterations and evaluations until the best value is below `target`, or `None`.
fn to_target(
    es: &mut CmaEs,
    seed: u64,
    f: impl Fn(&[f64]) -> f64 + Sync,
    target: f64,
) -> Option<(u64, u64)> {
    loop {
        let xs = es.ask(seed);
        assert!(
            xs.iter()
                .flatten()
                .all(|v| (es.config.lower..=es.config.upper).contains(v))
        );
        let fs: Vec<f64> = xs.par_iter().map(|x| f(x)).collect();
        let stop = es.tell(&xs, &fs);
        if es.best().is_some_and(|(_, b)| b < target) {
            return Some((es.iteration(), es.evaluations()));
        }
        if stop.is_some() {
            return None;
        }
    }
}

#[test]
fn default_parameters_match_the_tutorial() {
    let es = CmaEs::new(vec![0.5; 10], 0.3, CmaConfig::default());
    assert_eq!(es.lambda(), 10); // 4 + ⌊3 ln 10⌋
    assert_eq!(es.weights.len(), 5);
    assert!((es.weights.iter().sum::<f64>() - 1.0).abs() < 1e-15);
    assert!(es.weights.windows(2).all(|w| w[0] > w[1]));
    assert!((es.mueff - 3.1672).abs() < 1e-3, "{}", es.mueff);
    assert!(es.c1 + es.cmu <= 1.0);
    let es = CmaEs::new(vec![0.5; 30], 0.3, CmaConfig::default());
    assert_eq!(es.lambda(), 14);
}

#[test]
fn sphere_converges_inside_the_box() {
    for n in [5, 10] {
        let mut es = CmaEs::new(vec![0.7; n], 0.2, CmaConfig::default());
        let got = to_target(&mut es, 1, sphere_at(0.4), 1e-8);
        eprintln!("sphere n={n}: (iterations, evaluations) to 1e-8 = {got:?}");
        assert!(got.is_some_and(|(it, _)| it < 400), "n={n}: {got:?}");
        let (x, _) = es.best().expect("best");
        assert!(x.iter().all(|v| (v - 0.4).abs() < 1e-3));
    }
}

#[test]
fn rosenbrock_reaches_1e_6() {
    let config = CmaConfig {
        max_iterations: 5000,
        ..CmaConfig::default()
    };
    let mut hits = 0;
    for seed in 0..5 {
        let mut es = CmaEs::new(vec![0.5; 5], 0.1, config);
        let got = to_target(&mut es, seed, rosen_scaled, 1e-6);
        eprintln!("rosenbrock n=5 seed {seed}: (iterations, evaluations) to 1e-6 = {got:?}");
        if let Some((_, evals)) = got {
            assert!(evals < 20_000, "seed {seed}: {evals} evaluations");
            hits += 1;
        }
    }
    assert!(hits >= 4, "{hits}/5 seeds reached 1e-6");
}

#[test]
fn optimum_on_the_bound_is_reached_exactly() {
    // Sphere centred at (1.2, 0.5, …): the box optimum is (1, 0.5, …) with f = 0.04.
    let f =
        |x: &[f64]| (x[0] - 1.2).powi(2) + x[1..].iter().map(|v| (v - 0.5).powi(2)).sum::<f64>();
    let mut es = CmaEs::new(vec![0.3; 5], 0.2, CmaConfig::default());
    let stop = es.run(3, f);
    let (x, fx) = es.best().expect("best");
    eprintln!(
        "bounded: {stop:?} after {} iterations, f − 0.04 = {:e}, x = {x:?}",
        es.iteration(),
        fx - 0.04
    );
    assert_eq!(x[0], 1.0);
    assert!(x[1..].iter().all(|v| (v - 0.5).abs() < 1e-4), "{x:?}");
    assert!(fx - 0.04 < 1e-8);
    // The penalty keeps the raw mean near the bound, not drifting outward.
    assert!(es.mean[0] < 1.0 + 1e-2, "raw mean {}", es.mean[0]);
}

fn trajectory(seed: u64, threads: usize) -> Vec<u64> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool");
    pool.install(|| {
        let mut es = CmaEs::new(
            vec![0.2; 6],
            0.3,
            CmaConfig {
                max_iterations: 60,
                ..CmaConfig::default()
            },
        );
        let mut bits = Vec::new();
        loop {
            let xs = es.ask(seed);
            let fs: Vec<f64> = xs.par_iter().map(|x| rosen_scaled(x)).collect();
            let stop = es.tell(&xs, &fs);
            bits.extend(es.mean.iter().map(|v| v.to_bits()));
            bits.push(es.sigma.to_bits());
            if stop.is_some() {
                return bits;
            }
        }
    })
}

#[test]
fn same_seed_same_trajectory() {
    let one = trajectory(9, 1);
    assert_eq!(one, trajectory(9, 2));
    assert_eq!(one, trajectory(9, 3));
    assert_ne!(one, trajectory(10, 1));
}

#[test]
fn converged_on_a_flat_function_and_at_the_minimum() {
    let mut es = CmaEs::new(vec![0.5; 4], 0.2, CmaConfig::default());
    assert_eq!(es.run(1, |_| 3.0), Termination::Converged);
    assert_eq!(es.iteration(), 1);
    let mut es = CmaEs::new(vec![0.5; 4], 0.2, CmaConfig::default());
    assert_eq!(es.run(1, sphere_at(0.3)), Termination::Converged);
    assert!(es.best().is_some_and(|(_, f)| f < 1e-11));
}

#[test]
fn stagnated_when_nothing_improves() {
    let mut es = CmaEs::new(vec![0.5; 3], 0.2, CmaConfig::default());
    let mut stop = None;
    for t in 0..100 {
        let xs = es.ask(1);
        // Values rise every generation and differ within one, so nothing improves
        // and nothing converges.
        let fs: Vec<f64> = (0..xs.len())
            .map(|k| 100.0 + t as f64 + k as f64 * 1e-3)
            .collect();
        stop = es.tell(&xs, &fs);
        if stop.is_some() {
            break;
        }
    }
    assert_eq!(stop, Some(Termination::Stagnated { generations: 20 }));
    assert_eq!(es.iteration(), 21);
}

#[test]
fn max_iterations_caps_the_run() {
    let config = CmaConfig {
        max_iterations: 5,
        ..CmaConfig::default()
    };
    let mut es = CmaEs::new(vec![0.9; 5], 0.1, config);
    assert_eq!(es.run(1, sphere_at(0.1)), Termination::MaxIterations);
    assert_eq!(es.iteration(), 5);
    assert_eq!(es.evaluations(), 5 * es.lambda() as u64);
}

#[test]
fn sigma_too_small_when_fun_tolerance_is_off() {
    let config = CmaConfig {
        tol_fun: -1.0,
        max_iterations: 10_000,
        ..CmaConfig::default()
    };
    let mut es = CmaEs::new(vec![0.5; 3], 0.2, config);
    assert_eq!(es.run(2, sphere_at(0.25)), Termination::SigmaTooSmall);
    let n = es.dimension();
    assert!((0..n).all(|i| es.sigma() * es.c[i * n + i].sqrt() < 1e-12));
}

#[test]
fn condition_too_high_on_an_ill_conditioned_ellipsoid() {
    let config = CmaConfig {
        tol_fun: -1.0,
        tol_x: 0.0,
        max_iterations: 20_000,
        ..CmaConfig::default()
    };
    let f = |x: &[f64]| (x[0] - 0.5).powi(2) + 1e16 * (x[1] - 0.5).powi(2);
    let mut es = CmaEs::new(vec![0.3, 0.7], 0.1, config);
    let stop = es.run(4, f);
    eprintln!(
        "ellipsoid: {stop:?} after {} iterations, cond {:e}",
        es.iteration(),
        es.condition()
    );
    assert_eq!(stop, Termination::ConditionTooHigh);
}

#[test]
fn nan_values_are_worst() {
    // NaN on the right half: the run still finds the left-half optimum.
    let f = |x: &[f64]| {
        if x[0] > 0.6 {
            f64::NAN
        } else {
            sphere_at(0.3)(x)
        }
    };
    let mut es = CmaEs::new(vec![0.8; 4], 0.2, CmaConfig::default());
    es.run(5, f);
    let (x, fx) = es.best().expect("best");
    assert!(fx < 1e-8 && x[0] <= 0.6, "{fx} {x:?}");
}

#[test]
fn degenerate_inputs_do_not_panic() {
    let mut es = CmaEs::new(Vec::new(), 0.3, CmaConfig::default());
    assert_eq!(es.run(1, |_| 0.0), Termination::Converged);

    let weird = CmaConfig {
        lower: f64::NAN,
        upper: -4.0,
        lambda: Some(0),
        ..CmaConfig::default()
    };
    let mut es = CmaEs::new(vec![f64::NAN, 2.0], f64::NAN, weird);
    assert_eq!(es.config().lower, -4.0);
    assert_eq!(es.config().upper, 0.0);
    assert_eq!(es.lambda(), 2);
    es.run(1, sphere_at(-1.0));

    // Wrong lengths, missing values, injected candidates, tell without ask.
    let mut es = CmaEs::new(vec![0.5; 3], 0.2, CmaConfig::default());
    assert_eq!(es.tell(&[vec![0.1; 2]], &[]), None);
    let mut xs = es.ask(1);
    xs[0] = vec![0.3; 3];
    es.tell(&xs, &[1.0, f64::NAN]);
    assert_eq!(es.evaluations(), xs.len() as u64);
    assert!(es.best().is_some_and(|(x, f)| f == 1.0 && x == [0.3; 3]));
    let mut es = CmaEs::new(vec![0.5; 3], 0.2, CmaConfig::default());
    es.run(2, |x| if x[1] < 0.5 { f64::INFINITY } else { x[0] });
    assert!(es.mean().iter().all(|v| (0.0..=1.0).contains(v)));
}
