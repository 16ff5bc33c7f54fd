//! The interior-point method's settings.

/// Settings of the interior-point method.
#[derive(Clone, Debug)]
pub struct RiccatiSettings {
    /// Iteration cap.
    pub max_iter: u32,
    /// Tolerance on the stationarity residual (scaled by `1 + |g|_inf`). The defaults
    /// (1e-4 / 1e-6 / 1e-6) suit the RTI, whose QP is one Newton step of the NLP. On the
    /// paper's problem they take 2.3 iterations per step (1e-5 / 1e-7 / 1e-7: 2.4; 1e-7 /
    /// 1e-9 / 1e-9: 3.4), and move the applied inputs by less than 1 % of the RTI's own
    /// distance from converged SQP (the cross-check in `tests/backends.rs` asserts it). Under
    /// constraints they took 18,076 QP iterations over the shipped worlds where 1e-5 / 1e-7 /
    /// 1e-7 took 20,951 (-14 %; each of the three alone: -2 to -4 %), at most 4.2e-3 of a QP's
    /// own input step from its exact solution (`tests/constraints.rs`; 5.6e-4 before).
    pub tol_stat: f64,
    /// Tolerance on the equality residual.
    pub tol_eq: f64,
    /// Tolerance on the mean complementarity `mu`.
    pub tol_comp: f64,
    /// Least fraction of the step to the boundary: a step is `min(1, tau a_max)` with
    /// `tau = max(step_fraction, 1 - mu)` (Ipopt's rule) and `a_max` the longest step that keeps
    /// every slack and multiplier positive, not capped at 1. Near the solution the full step is
    /// then taken where the boundary lies just beyond it (an inactive bound's multiplier, which
    /// the Newton step sends to about 0), instead of 0.995 of it, which left 1/200 of every
    /// residual for a second iteration. See `warm_bound_mu` for the measurement.
    pub step_fraction: f64,
    /// Start from the last solution's multipliers (shifted by one stage after the controller's
    /// shift), with slacks and bound multipliers floored at `warm_floor`.
    pub warm_start: bool,
    /// Floor of warm-started slacks, of the bounds and the rows (a row's l1 slack: this times
    /// `1e-4 / max(rho, 1)`).
    pub warm_floor: f64,
    /// A warm-started bound multiplier is raised to at least `warm_bound_mu / s` (`s` its
    /// slack): the bound on its own central path at this `mu`, where it was floored at
    /// `warm_floor` (1e-2), which put an inactive bound's pair at `s * 1e-2` and the warm
    /// start's `mu` near 3e-3, three decades above `tol_comp`. With the fraction-to-the-boundary
    /// rule of `step_fraction`, the RTI's QP of the paper's problem is solved in one iteration
    /// in 171 of 200 steps (none before; two in 180). Measured with `quadpulley run W --plant
    /// model --set mpc.obstacle_method=M` over the shipped worlds, QP iterations in all / the
    /// largest step of any world / the steps of 12 or more, the old floors and step against
    /// these two: potential 12,209 / 24 / 26 -> 8,053 / 28 / 26 (the largest steps are the
    /// second after the hover guess, whose warm start is poor either way: see `warm_jump`);
    /// constraints 17,783 / 21 / 66 -> 17,030 / 21 / 70 (rapier plant: 19,669 / 16 / 86 ->
    /// 18,854 / 16 / 81). 1e-5 and 1e-6: about the same totals, the largest steps 3-9
    /// iterations more.
    pub warm_bound_mu: f64,
    /// In a QP without rows on (none laid out, or all of them off) whose measurement lies
    /// farther than this from the plan's first
    /// node (`|x0|_inf`, the warm start's equality residual), the bound multipliers are
    /// raised to `warm_jump_mu |x0|_inf / s`: a barrier as far from the boundaries as the
    /// step must travel, where `warm_bound_mu` takes short steps. It is the transient from a
    /// hover guess, whose first ten plans are far apart: the paper's problem (rapier plant)
    /// took 20 QP iterations at its second step with `warm_bound_mu` alone, 17 with the old
    /// floors, 8 with this. Over the shipped worlds under the potential (QP iterations in all
    /// / the largest step of any world / the steps of 12 or more, model plant): 8,053 / 28 /
    /// 26 without it, 7,668 / 22 / 3 with it. With the threshold at `warm_bound_mu /
    /// warm_jump_mu` instead: factor 10: 7,665 / 20 / 10; 30: 7,607 / 18 / 5; 100: 7,608 / 17
    /// / 4, but on the rapier plant, whose measurement lies 1e-6 to 1e-4 from the plan, the
    /// steps solved in one iteration went 171 -> 112 of 200. Not in QPs with rows, which
    /// center their rows on the jump already: there it took the rapier plant's shipped
    /// worlds from 18,854 to 19,009 QP iterations, the largest step from 16 to 19. The factor,
    /// with this threshold (model plant; rapier plant without realistic-fig2): 10: 7,772 / 73
    /// / 11 (one step of 73); 30: 7,662 / 22 / 4 (7,966 / 22 / 3); 100: 7,668 / 22 / 3 (8,062
    /// / 22 / 3); 300: 7,704 / 22 / 3 (8,233 / 22 / 3).
    pub warm_jump: f64,
    /// See `warm_jump`.
    pub warm_jump_mu: f64,
    /// Start cold instead when a row on is violated by more than this at `dw = 0` beyond the
    /// slack kept from the last solution (m, or the row's unit). Measured on the constrained
    /// worlds: 0.05 keeps paper-fig2 and paper-fig4c at 20 iterations or fewer per step (78-80
    /// with the retry) and takes fewer in all than 0.01 or 0.02.
    pub cold_violation: f64,
    /// A warm start is given up for a cold one after this many iterations in a row whose step
    /// is shorter than `stall_step` (0: never). Measured on the constrained worlds (`bench`,
    /// max QP iterations in a step): 2 and 0.2 with `split_steps` take stairs from 36 to 26,
    /// two-tunnels from 34 to 27; 3 and 0.1 to 27 and 28.
    pub stall_iterations: u32,
    /// See `stall_iterations`.
    pub stall_step: f64,
    /// A warm start (of a QP with rows) is also given up when after this many iterations the
    /// largest of its scaled residuals and `mu` has not fallen below `probe_decrease` times its
    /// start (0: never): one that creeps at long steps, which the stall rule misses. With
    /// `mu0_gap` 3 it took realistic-fig2's worst step from 76 QP iterations (60 of them warm)
    /// to 22; 5 missed it.
    pub probe_iterations: u32,
    /// See `probe_iterations`.
    pub probe_decrease: f64,
    /// A warm start (of a QP with rows) is also given up when its merit (the largest of its
    /// scaled residuals and `mu`) has not fallen below `probe_decrease` times its best in this
    /// many iterations (0: never): a cycle near the solution, whose steps are long and whose
    /// first iterations made progress, so that neither the stall rule nor the probe sees it.
    /// Found in the paper-figures sweep under constraints (ceiling at 1.9 m, tunnel to x = 5,
    /// a 0.15 kg load): one warm start ran all 60 iterations with its stationarity residual
    /// cycling between 1e-3 and 3e-2, 72 QP iterations with the cold restart; 6 takes that step
    /// to 25 and leaves every step of the shipped worlds as it was on both plants (5 changes
    /// some; 8: 27).
    pub progress_iterations: u32,
    /// The cold start after a warm start given up begins at the warm start's gap-free point
    /// ([`super::workspace::Work::warm_primal`]) with the barrier of the rows' violation there
    /// and the measurement's jump, not at `dw = 0`, where the route's pull of the plan's new
    /// last node leaves a shooting gap (up to 0.7 m in the cable's length at
    /// low-tunnel-30cm) that sets `mu0` near 100 (`mu0_gap`), 9 decades above the tolerance.
    /// Measured with the tolerances above and `restart_mu0_factor` 1 (`quadpulley run W --plant model --set
    /// mpc.obstacle_method=constraints` over the shipped worlds): 18,076 -> 17,746 QP
    /// iterations in all, the largest step of low-tunnel-30cm 20 -> 16 and of slalom 16 -> 13,
    /// the largest of any world 20 -> 19; some worlds' largest rose (actuator-limits 14 -> 19,
    /// fig4c 15 -> 18).
    pub restart_gap_free: bool,
    /// The gap-free restart's barrier is this times the cold start's rule (`mu0_scale`): the
    /// QP whose warm start failed is the harder kind, and a barrier a little farther from the
    /// boundaries keeps its steps long. Over the shipped worlds (QP iterations in all, the sum
    /// of each world's largest step, the steps of 16 or more, the largest), model plant / rapier
    /// plant: 1: 17,746, 322, 4, 19 / 19,782, 352, 4, 23 (moving-tunnel); 3: 17,783, 309, 3, 21
    /// / 19,669, 329, 4, 16; 10: 17,791, 299, 8, 19 / 19,982, 336, 8, 19; 30: 17,978, 314, 19,
    /// 26 / 20,244, 347, 20, 20.
    pub restart_mu0_factor: f64,
    /// Separate step lengths for the primal variables and slacks, and for the multipliers
    /// (as Ipopt's `alpha_pr`, `alpha_du`), in QPs with general rows: a soft row whose
    /// multiplier swings between its two barriers then no longer holds back the primal step
    /// (stairs 36 -> 29 QP iterations in the worst step alone). QPs without rows on take one
    /// step length, as before: also those whose rows are all off (a constrained plan far
    /// from every plate), which took two iterations where one does (paper-fig2's last 80
    /// steps under constraints).
    pub split_steps: bool,
    /// The cold start puts each row on the central path of its own one-row problem at
    /// `dw = 0` (`s l = sig nu = mu0`, `l + nu = rho`, `s - sig = d`) with
    /// `mu0 = mu0_scale rho max(v, mu0_gap e, mu0_violation)`, `v` the largest violation of a
    /// row at `dw = 0` and `e` the equality residual there (`x0`, the gaps `c_k`): the barrier
    /// scaled by the l1 penalty and by how far the rows are from holding, as HPIPM's `mu0`
    /// (`mu0_scale` 0: the old unit slacks and `rho / 2` multipliers). Measured on the
    /// constrained worlds (`quadpulley run W --set mpc.obstacle_method=constraints`, the max
    /// QP iterations in a step): 0.1 takes low-tunnel-30cm from 27 to 21-22 with
    /// `warm_center`, 0.01-0.3 all within 2 of it.
    pub mu0_scale: f64,
    /// See `mu0_scale` (m, or the row's unit).
    pub mu0_violation: f64,
    /// See `mu0_scale`. Without it (0) realistic-fig2, whose plant jumps away from the plan
    /// (the equality residual 2 at a cold restart), takes up to 39 QP iterations in a step
    /// from mu0 = 1 (24 with the old cold start); 2 takes it to 23. Sensitive: 1 and 3 let one
    /// step of low-tunnel-30cm cut at 1.8 s take 33 and 35 (2: 23).
    pub mu0_gap: f64,
    /// The warm start puts rows that just switched on, or are violated at `dw = 0` beyond
    /// their kept slack, on their own central path at `mu = warm_center rho max(v_i,
    /// mu0_violation)` (`v_i` the row's violation) instead of at the floors, which are far
    /// from it (0: the floors). 0.1 halves the cold restarts of stairs (30 -> 19) and
    /// window-above (17 -> 5); 1 raises the median.
    pub warm_center: f64,
    /// A row that was on in the last solve and is violated at the warm start's primal point
    /// (the new linearization moved it) keeps its multipliers, with its slack at this and its
    /// l1 slack at this plus the violation, where `warm_center` had put it on its own central
    /// path (0: that rule for these rows too). Centered, a row violated by a few mm took a
    /// multiplier near `0.8 rho` where the last solve had found tens: a stationarity residual
    /// of about 1e3 that the warm start crept through into a cold restart, on nearly every
    /// step of two-tunnels from 0.44 to 2.6 s. See `warm_row_mu` for the measurement.
    pub warm_violated_slack: f64,
    /// A warm-started row multiplier is raised to at least this over its slack (0: only the
    /// floor 1e-4). A row the last solve left inactive (`l` at the floor) whose slack the new
    /// linearization put at the floor `warm_floor` had a pair `s l` of 1e-6 where `mu` was
    /// 2e-2: the first Newton step crossed its barrier by 7 cm, step length 0.1. Over the
    /// shipped worlds under constraints (`quadpulley run W --plant P --set
    /// mpc.obstacle_method=constraints`), QP iterations in all / the largest step / the steps
    /// of 12 or more / the steps with a cold restart, model plant: both off 16,094 / 18 / 61 /
    /// 224; `warm_violated_slack` 1e-3 alone 15,177 / 21 / 56; with `warm_row_mu` 1e-3:
    /// 14,820 / 26 / 51; 3e-3: 14,696 / 24 / 51; 1e-2: 14,839 / 18 / 47 / 43; 3e-2: 15,053 / 21
    /// / 39; 0.1: 15,722 / 19 / 44; `warm_row_mu` 1e-2 alone: 15,815 / 23 / 64. Rapier plant,
    /// both off / both on: 18,254 / 18 / 84 -> 16,150 / 19 / 41.
    pub warm_row_mu: f64,
}

impl Default for RiccatiSettings {
    fn default() -> Self {
        Self {
            max_iter: 60,
            tol_stat: 1e-4,
            tol_eq: 1e-6,
            tol_comp: 1e-6,
            step_fraction: 0.995,
            warm_start: WARM_START_DEFAULT,
            warm_floor: 1e-2,
            warm_bound_mu: 1e-4,
            warm_jump: 1e-3,
            warm_jump_mu: 100.0,
            cold_violation: 0.05,
            stall_iterations: 2,
            stall_step: 0.2,
            probe_iterations: 3,
            probe_decrease: 0.5,
            progress_iterations: 6,
            restart_gap_free: true,
            restart_mu0_factor: 3.0,
            split_steps: true,
            mu0_scale: 0.1,
            mu0_violation: 0.01,
            mu0_gap: 2.0,
            warm_center: 0.1,
            warm_violated_slack: 1e-3,
            warm_row_mu: 1e-2,
        }
    }
}

/// Whether the backend warm starts by default (see the README's benchmark for the measurement).
const WARM_START_DEFAULT: bool = true;
