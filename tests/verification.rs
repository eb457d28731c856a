//! Verification scenes with exact answers, each holding only the effects it needs, run under
//! refinement: L2 errors and their observed convergence order.

use thermosph::domain::SerialDomain;
use thermosph::kernel::{Kernel, WendlandC2};
use thermosph::math::Vector;
use thermosph::params::{self, Params};
use thermosph::particles::{Particles, FLUID};
use thermosph::setup::initial_particles;
use thermosph::solver::Solver;

/// A shipped case from `cases/` with `--set` style overrides.
fn shipped(name: &str, overrides: &[String]) -> Params {
    let text =
        std::fs::read_to_string(format!("{}/cases/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap();
    params::load(&text, overrides).expect("case is valid").1
}

/// Run the scene from its initial state, landing exactly on each of `times`, and return there
/// the root mean square of `error(particles, i, time)` over the fluid particles.
fn rms_errors(
    prm: &Params,
    times: &[f64],
    error: impl Fn(&Particles, usize, f64) -> f64,
) -> Vec<f64> {
    let mut s = Solver::new(prm.clone(), initial_particles(prm), SerialDomain).unwrap();
    times
        .iter()
        .map(|&t_end| {
            while s.time < t_end {
                s.dt = s.dt.min(t_end - s.time);
                s.advance().unwrap();
            }
            let fluid: Vec<usize> = (0..s.p.n_owned).filter(|&i| s.p.kind[i] == FLUID).collect();
            let sq: f64 = fluid.iter().map(|&i| error(&s.p, i, s.time).powi(2)).sum();
            (sq / fluid.len() as f64).sqrt()
        })
        .collect()
}

/// Observed order of convergence from errors at successive doublings of resolution.
fn orders(errors: &[f64]) -> Vec<f64> {
    errors.windows(2).map(|e| (e[0] / e[1]).log2()).collect()
}

/// Two-layer slab 0 < x < 1, conductivity `k1` left of `a` and `k2` right of it, rho c_p = 1,
/// T(0) = 1, T(1) = 0, T = 0 at t = 0. T = Ts + sum_n b_n X_n(x) exp(-lambda_n^2 t), with the
/// piecewise-linear steady profile Ts and the eigenfunctions X = sin(lambda x/sqrt(k1)) (x < a),
/// C sin(lambda (1 - x)/sqrt(k2)) (x > a), whose temperature and flux k X' are continuous at a:
/// sqrt(k1) cos(lambda a/sqrt(k1)) sin(lambda (1-a)/sqrt(k2))
///   + sqrt(k2) sin(lambda a/sqrt(k1)) cos(lambda (1-a)/sqrt(k2)) = 0.
struct CompositeSlab {
    k1: f64,
    k2: f64,
    a: f64,
    modes: Vec<(f64, f64, f64)>, // (lambda, C, b)
}

impl CompositeSlab {
    fn new(k1: f64, k2: f64, a: f64, lambda_max: f64) -> Self {
        let (s1, s2) = (k1.sqrt(), k2.sqrt());
        let f = |l: f64| {
            s1 * (l * a / s1).cos() * (l * (1.0 - a) / s2).sin()
                + s2 * (l * a / s1).sin() * (l * (1.0 - a) / s2).cos()
        };
        let mut slab = Self { k1, k2, a, modes: Vec::new() };
        let step = 1e-3;
        let mut l = step;
        while l < lambda_max {
            if f(l) * f(l + step) < 0.0 {
                let (mut lo, mut hi) = (l, l + step);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    if f(lo) * f(mid) <= 0.0 {
                        hi = mid
                    } else {
                        lo = mid
                    }
                }
                let lam = 0.5 * (lo + hi);
                // C from continuity of T, or of the flux where sin(lambda (1-a)/sqrt(k2)) ~ 0.
                let (sa, sb) = ((lam * a / s1).sin(), (lam * (1.0 - a) / s2).sin());
                let c = if sb.abs() > 0.1 {
                    sa / sb
                } else {
                    -s1 * (lam * a / s1).cos() / (s2 * (lam * (1.0 - a) / s2).cos())
                };
                slab.modes.push((lam, c, 0.0));
            }
            l += step;
        }
        // b_n = int (0 - Ts) X_n / int X_n^2 (weight rho c_p = 1), midpoint rule.
        let m = 200_000;
        for k in 0..slab.modes.len() {
            let (lam, c, _) = slab.modes[k];
            let (mut num, mut den) = (0.0, 0.0);
            for q in 0..m {
                let x = (q as f64 + 0.5) / m as f64;
                let xn = slab.mode(lam, c, x);
                num -= slab.steady(x) * xn;
                den += xn * xn;
            }
            slab.modes[k].2 = num / den;
        }
        slab
    }
    fn mode(&self, lam: f64, c: f64, x: f64) -> f64 {
        if x < self.a {
            (lam * x / self.k1.sqrt()).sin()
        } else {
            c * (lam * (1.0 - x) / self.k2.sqrt()).sin()
        }
    }
    fn steady(&self, x: f64) -> f64 {
        let q = 1.0 / (self.a / self.k1 + (1.0 - self.a) / self.k2);
        if x < self.a {
            1.0 - q * x / self.k1
        } else {
            q * (1.0 - x) / self.k2
        }
    }
    fn at(&self, x: f64, t: f64) -> f64 {
        self.steady(x)
            + self
                .modes
                .iter()
                .map(|&(l, c, b)| b * self.mode(l, c, x) * (-l * l * t).exp())
                .sum::<f64>()
    }
}

/// The slab in SPH: `nx` particles across, periodic along y with six rows, the right half
/// 100 times less conductive. Returns the RMS error of T against the series at each time.
fn slab_errors(nx: usize, exact: &CompositeSlab, times: &[f64], lateral: &[&str]) -> Vec<f64> {
    let mut sets = vec![
        format!("resolution.nx={nx}"),
        format!("geometry.height={}", 6.0 / nx as f64),
        format!("fluid.conductivity={}", exact.k1),
        format!("regions=[{{ x = [{}, 2.0], conductivity = {} }}]", exact.a, exact.k2),
    ];
    sets.extend(lateral.iter().map(|s| s.to_string()));
    let prm = shipped("slab_conduction_jump.toml", &sets);
    rms_errors(&prm, times, |p, i, time| p.temp.as_ref().unwrap()[i] - exact.at(p.pos[i].x, time))
}

/// What one time of a refinement study must show: the finest RMS error below `max_error`, and
/// the observed order of each doubling (20 -> 40, 40 -> 80) above its minimum.
struct Expect {
    time: f64,
    max_error: f64,
    min_orders: [f64; 2],
}

/// Where `THERMOSPH_RECORD` names a file, append one JSON line to it: the scene, the time (or
/// null) and the RMS errors at the resolutions `nx`. `scripts/verification.py` makes the
/// tables of the docs from these records.
fn record(scene: &str, time: Option<f64>, nx: &[usize], errors: &[f64]) {
    use std::io::Write;
    if let Some(path) = std::env::var_os("THERMOSPH_RECORD") {
        let line =
            serde_json::json!({ "scene": scene, "time": time, "nx": nx, "rms_error": errors });
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .expect("the record is writable");
        writeln!(f, "{line}").expect("the record is writable");
    }
}

/// Assert `errors` (at nx = 20, 40, 80) against `expect`, printing and recording the errors and
/// orders.
fn assert_converges(what: &str, errors: &[f64], expect: &Expect) {
    let o = orders(errors);
    println!("{what}, t = {}: RMS errors {errors:?} at nx = 20, 40, 80; orders {o:?}", expect.time);
    record(what, Some(expect.time), &[20, 40, 80], errors);
    assert!(
        errors[2] < expect.max_error,
        "{what}: RMS error {} at nx = 80, t = {}",
        errors[2],
        expect.time
    );
    for (k, (&order, &min)) in o.iter().zip(&expect.min_orders).enumerate() {
        let (coarse, fine) = (20 << k, 40 << k);
        assert!(order > min, "{what}: observed order {order:.3} from nx = {coarse} to {fine} at t = {} (at least {min})", expect.time);
    }
}

/// The SPH slab (`what` it is) at nx = 20, 40, 80 against the series at each expected time.
fn slab_converges(what: &str, k2: f64, lateral: &[&str], expect: &[Expect]) {
    // Modes up to lambda = 60 decay by exp(-70) or more by t = 0.02. With many more modes the
    // series reproduces the initial state T = 0 (it converges slowly there).
    let exact = CompositeSlab::new(1.0, k2, 0.5, 60.0);
    let fine = CompositeSlab::new(1.0, k2, 0.5, 400.0);
    for x in [0.25, 0.75] {
        assert!(fine.at(x, 0.0).abs() < 1e-2, "series at t = 0, x = {x}: {}", fine.at(x, 0.0));
        assert!((fine.at(x, 0.02) - exact.at(x, 0.02)).abs() < 1e-12, "truncation at x = {x}");
    }
    let times: Vec<f64> = expect.iter().map(|e| e.time).collect();
    let errors: Vec<Vec<f64>> =
        [20, 40, 80].iter().map(|&nx| slab_errors(nx, &exact, &times, lateral)).collect();
    for (k, e) in expect.iter().enumerate() {
        let at: Vec<f64> = errors.iter().map(|v| v[k]).collect();
        assert_converges(&format!("slab, {what}"), &at, e);
    }
}

/// Second order at every doubling, early (t = 0.02) and late (t = 0.2).
const SECOND_ORDER: [Expect; 2] = [
    Expect { time: 0.02, max_error: 5e-5, min_orders: [1.9, 1.9] },
    Expect { time: 0.2, max_error: 1e-5, min_orders: [1.9, 1.9] },
];

#[test]
fn transient_conduction_in_one_material_converges_at_second_order() {
    slab_converges("one material, periodic", 1.0, &[], &SECOND_ORDER);
}

/// The same slab between adiabatic bottom and top walls with mirror images (not periodic):
/// the zero-flux condition is exact, so it converges like the periodic slab.
#[test]
fn transient_conduction_between_mirrored_adiabatic_walls_converges_at_second_order() {
    let lateral = [
        "geometry.periodic_y=false",
        "walls.bottom={}",
        "walls.top={}",
        "thermal.adiabatic_walls=\"mirror\"",
    ];
    slab_converges("one material, between mirrored adiabatic walls", 1.0, &lateral, &SECOND_ORDER);
}

/// Across a 1:100 jump the harmonic-mean pair conductivity is exact only for pairs that
/// straddle the interface symmetrically. While the transient dominates (t = 0.2) the error
/// falls at second order; by t = 1 what is left is mostly the steady profile's error at the
/// interface, which is first order only asymptotically: its orders are 0.16, 0.55 and 0.81 for
/// 20 -> 40 -> 80 -> 160 at t = 3 (errors 7.9e-4, 7.1e-4, 4.8e-4, 2.8e-4), and at t = 1 the
/// last doubling here stalls at 0.16 (0.62 from 80 to 160). So the test holds that doubling to
/// not growing, and the error to its bound.
#[test]
fn transient_conduction_across_a_conductivity_jump_converges_to_the_series_solution() {
    // By t = 0.2 the heat has crossed into the poor conductor over several spacings.
    let expect = [
        Expect { time: 0.2, max_error: 1e-3, min_orders: [1.9, 2.2] },
        Expect { time: 1.0, max_error: 6e-4, min_orders: [2.2, 0.1] },
    ];
    slab_converges("conductivity 1:100", 0.01, &[], &expect);
}

/// Start-up of Poiseuille flow between walls at x = 0 and x = 1, periodic along y, driven by
/// gravity g along -y:
/// v(x, t) = -g/(2 nu) x (1 - x) + sum_{n odd} 4 g/(nu n^3 pi^3) sin(n pi x) exp(-n^2 pi^2 nu t).
/// Returns the RMS error of v over the fluid at each time, in units of the steady maximum.
fn poiseuille_errors(nx: usize, h_factor: f64, rows: usize, times: &[f64]) -> Vec<f64> {
    let sets = [
        format!("resolution.nx={nx}"),
        format!("resolution.h_factor={h_factor}"),
        format!("geometry.height={}", rows as f64 / nx as f64),
    ];
    let prm = shipped("poiseuille.toml", &sets);
    let (g, nu) = (prm.gravity, prm.nu);
    let exact = |x: f64, t: f64| -> f64 {
        let pi = std::f64::consts::PI;
        let series: f64 = (0..200)
            .map(|k| (2 * k + 1) as f64)
            .map(|n| {
                4.0 * g / (nu * (n * pi).powi(3))
                    * (n * pi * x).sin()
                    * (-(n * pi).powi(2) * nu * t).exp()
            })
            .sum();
        -g / (2.0 * nu) * x * (1.0 - x) + series
    };
    let v_max = g / (8.0 * nu);
    let err = |p: &Particles, i: usize, time: f64| {
        (p.vel.as_ref().expect("velocity")[i] - Vector::new(0.0, exact(p.pos[i].x, time))).norm()
            / v_max
    };
    rms_errors(&prm, times, err)
}

/// At the shipped h = 1.3 dx the first doubling converges at about second order; the second
/// stalls (1.32 at t = 0.5, 0.62 at t = 3, and from 80 to 160 the error no longer falls:
/// 1.44e-4 -> 1.39e-4 and 4.7e-4 -> 5.8e-4). The floor is the lattice's: the rows slide past
/// each other, and on the sheared lattice the viscous sum's error at a fixed h/dx this small
/// does not shrink with dx. At h = 1.6 dx the same scene converges (next test). So the test
/// holds the stalled doubling to a positive order and the error to its bound.
#[test]
fn poiseuille_start_up_converges_to_the_series_solution() {
    let expect = [
        Expect { time: 0.5, max_error: 2e-4, min_orders: [1.9, 1.2] },
        Expect { time: 3.0, max_error: 6e-4, min_orders: [1.6, 0.5] },
    ];
    let times: Vec<f64> = expect.iter().map(|e| e.time).collect();
    let errors: Vec<Vec<f64>> =
        [20, 40, 80].iter().map(|&nx| poiseuille_errors(nx, 1.3, 6, &times)).collect();
    for (k, e) in expect.iter().enumerate() {
        let at: Vec<f64> = errors.iter().map(|v| v[k]).collect();
        assert_converges("Poiseuille, h = 1.3 dx", &at, e);
    }
}

/// With h = 1.6 dx (ten rows, so that the periodic height holds two supports) the doubling that
/// stalls at h = 1.3 dx converges faster than second order by t = 3 (7.9e-4 -> 1.2e-4).
#[test]
fn poiseuille_at_a_wider_kernel_converges_where_the_narrow_one_stalls() {
    let e: Vec<f64> =
        [40, 80].iter().map(|&nx| poiseuille_errors(nx, 1.6, 10, &[3.0])[0]).collect();
    let order = (e[0] / e[1]).log2();
    println!("Poiseuille, h = 1.6 dx, t = 3: RMS errors {e:?} at nx = 40, 80; order {order:.3}");
    record("Poiseuille, h = 1.6 dx", Some(3.0), &[40, 80], &e);
    assert!(
        e[1] < 1.5e-4 && order > 2.3,
        "Poiseuille at h = 1.6 dx: errors {e:?}, order {order:.3} from nx = 40 to 80"
    );
}

/// The lid-driven cavity at Re = 100 run to steady state (or its end time), then the
/// centre-line velocities at Ghia's points averaged over 5 s (20 samples): RMS errors against
/// Ghia, Ghia & Shin (1982), in lid-speed units. The particles' noise makes the instantaneous
/// errors at 40 x 40 wander between about 0.006 and 0.023 from one second to the next, so a
/// single snapshot would say more about when it was taken than about the scheme.
fn lid_driven_errors(nx: usize) -> (f64, f64) {
    let prm = shipped("lid_driven_re100.toml", &[format!("resolution.nx={nx}")]);
    let mut s = Solver::new(prm.clone(), initial_particles(&prm), SerialDomain).unwrap();
    while s.time < prm.end_time && !s.is_steady() {
        s.advance().unwrap();
    }
    println!("nx = {nx}: steady {} at t = {}", s.is_steady(), s.time);
    let k = WendlandC2::new(prm.h);
    let (samples, every, start) = (20, 0.25, s.time);
    let (mut u, mut v) = (Vec::new(), Vec::new());
    for n in 1..=samples {
        while s.time < start + n as f64 * every {
            s.advance().unwrap();
        }
        let fluid: Vec<usize> = (0..s.p.n_owned).filter(|&i| s.p.kind[i] == FLUID).collect();
        let pos: Vec<_> = fluid.iter().map(|&i| s.p.pos[i]).collect();
        let vel: Vec<_> = fluid.iter().map(|&i| s.p.vel.as_ref().expect("velocity")[i]).collect();
        let (un, vn) = thermosph::benchmark::ghia_profiles(&k, &pos, &vel, 1.0, 1.0);
        let add = |sum: &mut Vec<f64>, x: Vec<f64>| {
            sum.resize(x.len(), 0.0);
            sum.iter_mut().zip(x).for_each(|(s, x)| *s += x / samples as f64);
        };
        add(&mut u, un);
        add(&mut v, vn);
    }
    thermosph::benchmark::ghia_errors(&u, &v)
}

/// Averaged errors measured: (u, v) 0.040 / 0.011 at 20 x 20 and 0.0065 / 0.0024 at 40 x 40
/// (the code before the fused pair terms, which differs at round-off: 0.039 / 0.018 and
/// 0.0083 / 0.0027).
#[test]
fn lid_driven_cavity_converges_to_ghia() {
    let e: Vec<(f64, f64)> = [20, 40].iter().map(|&nx| lid_driven_errors(nx)).collect();
    println!("lid-driven Re = 100: RMS (u, v) errors {e:?} at nx = 20, 40");
    record(
        "lid-driven cavity Re = 100, u on x = 1/2, against Ghia et al. (1982)",
        None,
        &[20, 40],
        &[e[0].0, e[1].0],
    );
    record(
        "lid-driven cavity Re = 100, v on y = 1/2, against Ghia et al. (1982)",
        None,
        &[20, 40],
        &[e[0].1, e[1].1],
    );
    for (k, name) in [(0, "u"), (1, "v")] {
        let pick = |p: &(f64, f64)| if k == 0 { p.0 } else { p.1 };
        let order = (pick(&e[0]) / pick(&e[1])).log2();
        assert!(pick(&e[1]) < 0.01, "{name} error {} at nx = 40", pick(&e[1]));
        assert!(order > 0.8, "{name} error order {order}: {e:?}");
    }
}
