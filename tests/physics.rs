//! Physics checks of the analytic model against laws it must obey.

use proptest::prelude::*;
use quadpulley::model::{self, NX, Params, State, energy, idx, input_power, project};

/// A random state on the manifold (`|p| = 1`, `p . omega = 0`), away from singularities.
fn state_strategy() -> impl Strategy<Value = State> {
    (
        prop::array::uniform3(-2.0..2.0f64),
        prop::array::uniform3(-1.0..1.0f64),
        prop::array::uniform3(-0.6..0.6f64),
        prop::array::uniform3(-2.0..2.0f64),
        prop::array::uniform3(-2.0..2.0f64),
        prop::array::uniform3(-2.0..2.0f64),
        0.2..1.0f64,
        -0.5..0.5f64,
    )
        .prop_filter_map(
            "cable direction must not vanish",
            |(xl, p, phi, vl, w, om, l, ld)| {
                let n = (p[0] * p[0] + p[1] * p[1] + (p[2] - 1.5).powi(2)).sqrt();
                (n > 0.1).then(|| {
                    let mut x = [0.0; NX];
                    x[..3].copy_from_slice(&xl);
                    x[3..6].copy_from_slice(&[p[0], p[1], p[2] - 1.5]);
                    x[6..9].copy_from_slice(&phi);
                    x[9..12].copy_from_slice(&vl);
                    x[12..15].copy_from_slice(&w);
                    x[15..18].copy_from_slice(&om);
                    x[idx::L] = l;
                    x[idx::L_DOT] = ld;
                    project(&mut x);
                    x
                })
            },
        )
}

fn input_strategy() -> impl Strategy<Value = [f64; 5]> {
    (
        15.0..30.0f64,
        -0.1..0.1f64,
        -0.1..0.1f64,
        -0.1..0.1f64,
        -0.2..0.2f64,
    )
        .prop_map(|(f, a, b, c, t)| [f, a, b, c, t])
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// dE/dt along the flow equals the power the inputs deliver.
    #[test]
    fn energy_rate_identity(x in state_strategy(), u in input_strategy()) {
        let prm = Params::paper();
        let xd = model::dynamics(&prm, &x, &u).unwrap();
        let h = 1e-6;
        let xp: State = std::array::from_fn(|i| x[i] + h * xd[i]);
        let xm: State = std::array::from_fn(|i| x[i] - h * xd[i]);
        let de = (energy(&prm, &xp) - energy(&prm, &xm)) / (2.0 * h);
        let pw = input_power(&prm, &x, &u);
        prop_assert!((de - pw).abs() < 1e-5 * (1.0 + pw.abs()), "dE/dt {de} vs power {pw}");
    }

    /// Newton's second law for the whole system: the rate of total linear momentum is
    /// thrust minus weight (the cable tension is internal).
    #[test]
    fn total_momentum_rate_is_external_force(x in state_strategy(), u in input_strategy()) {
        let prm = Params::paper();
        let momentum = |x: &State| -> [f64; 3] {
            let vq = model::quadrotor_velocity(x);
            std::array::from_fn(|i| prm.m_l * x[idx::V_L + i] + prm.m_q * vq[i])
        };
        let xd = model::dynamics(&prm, &x, &u).unwrap();
        let h = 1e-6;
        let xp: State = std::array::from_fn(|i| x[i] + h * xd[i]);
        let xm: State = std::array::from_fn(|i| x[i] - h * xd[i]);
        let (mp, mm) = (momentum(&xp), momentum(&xm));
        let zb = model::body_z(&[x[6], x[7], x[8]]);
        for i in 0..3 {
            let rate = (mp[i] - mm[i]) / (2.0 * h);
            let force = u[0] * zb[i] - if i == 2 { (prm.m_q + prm.m_l) * prm.g } else { 0.0 };
            prop_assert!((rate - force).abs() < 1e-5 * (1.0 + force.abs()), "axis {i}: {rate} vs {force}");
        }
    }
}

/// Zero crossings of the cable's x component, for the swing period; also the mean cable length
/// over the measured swings (the reel holds `L` only on average: the tension oscillates).
fn swing_period(prm: &Params, l: f64, amplitude: f64, seconds: f64) -> (f64, f64) {
    let mut x = model::hanging_state([0.0, 0.0, 1.0], l);
    x[idx::P] = amplitude.sin();
    x[idx::P + 2] = -amplitude.cos();
    let u = prm.hover_input();
    let h = 1e-3;
    let mut crossings = Vec::new();
    let mut prev = x[idx::P];
    let mut lengths = Vec::new();
    let steps = (seconds / h) as usize;
    for k in 0..steps {
        model::simulate_fine(prm, &mut x, &u, h, h).unwrap();
        let cur = x[idx::P];
        if prev > 0.0 && cur <= 0.0 {
            // linear interpolation of the downward crossing
            crossings.push((k as f64 + prev / (prev - cur)) * h);
        }
        prev = cur;
        if !crossings.is_empty() {
            lengths.push(x[idx::L]);
        }
    }
    assert!(crossings.len() >= 3, "too few swings");
    let period = (crossings[crossings.len() - 1] - crossings[0]) / (crossings.len() - 1) as f64;
    (period, lengths.iter().sum::<f64>() / lengths.len() as f64)
}

#[test]
fn free_swing_period_has_free_pivot() {
    let prm = Params::paper();
    let l = 0.8;
    let free =
        |l: f64| 2.0 * std::f64::consts::PI * (prm.m_q * l / ((prm.m_q + prm.m_l) * prm.g)).sqrt();
    assert!(
        (free(l) - 1.751).abs() < 1e-3,
        "conventions.md quotes 1.751 s, formula gives {}",
        free(l)
    );
    let (measured, l_mean) = swing_period(&prm, l, 0.01, 9.0);
    assert!(
        (l_mean - l).abs() < 5e-3,
        "the reel let the cable drift to {l_mean}"
    );
    let expected = free(l_mean);
    let fixed = 2.0 * std::f64::consts::PI * (l / prm.g).sqrt();
    assert!(
        (measured - expected).abs() / expected < 5e-4,
        "period {measured} vs {expected}"
    );
    assert!(
        (measured - fixed).abs() > 0.03,
        "indistinguishable from the fixed pivot {fixed}"
    );
}

#[test]
fn energy_is_conserved_without_work() {
    // hover thrust and pulley torque hold; with no Ldot and level attitude the inputs do no
    // work to first order, but thrust does work as the quadrotor bobs: compare with the integral
    // of the input power instead.
    let prm = Params::paper();
    let mut x = model::hanging_state([0.0, 0.0, 1.0], 0.7);
    x[idx::P] = 0.3f64.sin();
    x[idx::P + 2] = -0.3f64.cos();
    let u = prm.hover_input();
    let h = 1e-3;
    let e0 = energy(&prm, &x);
    let mut work = 0.0;
    for _ in 0..3000 {
        let p0 = input_power(&prm, &x, &u);
        model::simulate_fine(&prm, &mut x, &u, h, h).unwrap();
        work += 0.5 * h * (p0 + input_power(&prm, &x, &u));
    }
    let e1 = energy(&prm, &x);
    assert!(
        (e1 - e0 - work).abs() < 1e-4 * e0.abs(),
        "dE {} vs work {work}",
        e1 - e0
    );
}
