//! The fit's schedule, apart from the model: how the budget of iterations is shared between
//! L-BFGS and Newton steps, when the search restarts, and how a step is backtracked. Functions
//! of the stages the fit runs (given as closures), so that each rule is tested on its own.

use super::Curvature;
use crate::offline::OfflineError;

/// The most Newton steps in one fit, and the most restarts of L-BFGS after them.
const NEWTON_STEPS: u32 = 8;
const RESTARTS: u32 = 2;

/// Where the schedule stopped, and what it took.
pub(super) struct Stopped {
    pub(super) theta: Vec<f64>,
    pub(super) iterations: u64,
    pub(super) evaluations: u64,
    pub(super) curvature: Curvature,
    pub(super) restarts: u32,
    pub(super) newton_steps: u32,
}

/// L-BFGS (`minimise(theta, budget)`: where it stopped, its iterations and evaluations) from
/// `theta`, then Newton steps (`newton`: the next theta and its evaluations, `None` where no
/// step helps) until `curvature` says converged, and L-BFGS again from there, twice at most.
/// Every iteration and Newton step counts against `max_iters`; Newton steps keep a share of it
/// (up to 8, never more than half), and each stage gets at least one iteration while any is left.
pub(super) fn schedule(
    max_iters: u64,
    mut theta: Vec<f64>,
    minimise: impl Fn(&[f64], u64) -> Result<(Vec<f64>, u64, u64), OfflineError>,
    curvature_at: impl Fn(&[f64]) -> Result<Curvature, OfflineError>,
    newton: impl Fn(&[f64], &Curvature) -> Result<Option<(Vec<f64>, u64)>, OfflineError>,
) -> Result<Stopped, OfflineError> {
    let (mut iterations, mut evaluations, mut restarts, mut newton_steps) = (0, 0, 0, 0);
    let reserve = (max_iters / 2).min(u64::from(NEWTON_STEPS));
    loop {
        let left = max_iters.saturating_sub(iterations + u64::from(newton_steps));
        let (next, it, ev) = minimise(&theta, left.saturating_sub(reserve).max(left.min(1)))?;
        theta = next;
        iterations += it;
        evaluations += ev;
        let mut curvature = curvature_at(&theta)?;
        evaluations += curvature.evaluations;
        // Newton from where the quasi-Newton search stopped: near a minimum it doubles the
        // digits each step, where L-BFGS may stop on a cost that barely changes.
        while !curvature.converged()
            && curvature.undetermined.is_empty()
            && newton_steps < NEWTON_STEPS
            && iterations + u64::from(newton_steps) < max_iters
        {
            let Some((next, ev)) = newton(&theta, &curvature)? else { break };
            theta = next;
            newton_steps += 1;
            curvature = curvature_at(&theta)?;
            evaluations += ev + curvature.evaluations;
        }
        let settled = curvature.converged() || !curvature.undetermined.is_empty();
        if settled || restarts >= RESTARTS || iterations + u64::from(newton_steps) >= max_iters {
            return Ok(Stopped { theta, iterations, evaluations, curvature, restarts, newton_steps });
        }
        restarts += 1;
    }
}

/// One Newton step from theta along `step` (`None` where H is not positive definite),
/// backtracked until `cost` falls below its value at theta: the new theta and the evaluations it
/// took, the one at theta included; `None` where no step length helps.
pub(super) fn newton(
    theta: &[f64],
    step: Option<&[f64]>,
    cost: impl Fn(&[f64]) -> Result<f64, OfflineError>,
) -> Result<Option<(Vec<f64>, u64)>, OfflineError> {
    let Some(step) = step else { return Ok(None) };
    let at = cost(theta)?;
    Ok(backtrack(theta, step, at, |next| cost(next).ok()).map(|(next, _, tries)| (next, tries + 1)))
}

/// theta - length step for the first length of 1, 1/2, 1/4, ... (20 tries) at which `cost`
/// (`None` where it cannot be evaluated) falls below `at`: the new theta, its cost and the tries;
/// `None` if none does.
pub(super) fn backtrack(
    theta: &[f64],
    step: &[f64],
    at: f64,
    cost: impl Fn(&[f64]) -> Option<f64>,
) -> Option<(Vec<f64>, f64, u64)> {
    let mut length = 1.0;
    for tries in 1..=20 {
        let next: Vec<f64> = theta.iter().zip(step).map(|(t, s)| t - length * s).collect();
        if let Some(c) = cost(&next)
            && c < at
        {
            return Some((next, c, tries));
        }
        length *= 0.5;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::cell::RefCell;

    /// A curvature that has converged or not, or leaves a direction undetermined, taking
    /// `evaluations`.
    fn curvature(converged: bool, undetermined: bool, evaluations: u64) -> Curvature {
        Curvature {
            gradient: vec![0.0],
            covariance: vec![vec![1.0]],
            step: Some(vec![0.1]),
            newton_step: vec![if converged { 0.0 } else { 1.0 }],
            undetermined: if undetermined { vec!["a - b".into()] } else { Vec::new() },
            evaluations,
        }
    }

    /// A scripted fit on one number: L-BFGS adds 10 to theta and takes `iterations(budget)`
    /// iterations and 12 evaluations, the curvature (3 evaluations) has converged from
    /// `converged_from` on, a Newton step adds 1 (4 evaluations) or fails. Returns the stop and the
    /// budgets L-BFGS was given.
    fn run(
        max_iters: u64,
        iterations: impl Fn(u64) -> u64,
        converged_from: f64,
        newton_helps: bool,
    ) -> (Stopped, Vec<u64>) {
        let budgets = RefCell::new(Vec::new());
        let stopped = schedule(
            max_iters,
            vec![0.0],
            |theta, budget| {
                budgets.borrow_mut().push(budget);
                Ok((vec![theta[0] + 10.0], iterations(budget), 12))
            },
            |theta| Ok(curvature(theta[0] >= converged_from, false, 3)),
            |theta, _| Ok(newton_helps.then(|| (vec![theta[0] + 1.0], 4))),
        )
        .unwrap();
        (stopped, budgets.into_inner())
    }

    /// Converged where L-BFGS stopped: no Newton step, no restart; L-BFGS got the budget less
    /// the Newton reserve (8 of 100, 5 of 10, 1 of 3; nothing of 1).
    #[test]
    fn lbfgs_gets_the_budget_less_the_newton_reserve() {
        for (max_iters, budget) in [(100, 92), (10, 5), (3, 2), (1, 1)] {
            let (s, budgets) = run(max_iters, |_| 1, 10.0, true);
            assert_eq!(budgets, [budget], "max_iters {max_iters}");
            assert_eq!((s.theta, s.iterations, s.evaluations, s.restarts, s.newton_steps), (vec![10.0], 1, 15, 0, 0));
        }
    }

    /// Not converged where L-BFGS stopped (theta 10): Newton steps to 12, each with its own
    /// evaluations and a curvature's.
    #[test]
    fn newton_steps_run_until_converged() {
        let (s, budgets) = run(100, |_| 5, 12.0, true);
        assert_eq!(budgets, [92]);
        assert_eq!((s.theta, s.iterations, s.restarts, s.newton_steps), (vec![12.0], 5, 0, 2));
        assert_eq!(s.evaluations, 12 + 3 + 2 * (4 + 3));
        assert!(s.curvature.converged());
    }

    /// Never converged: 8 Newton steps in all, two restarts with the budget that is left (100 - 13
    /// - 8, then 100 - 18 - 8), and no Newton step after the eighth.
    #[test]
    fn the_search_restarts_twice_and_takes_eight_newton_steps_at_most() {
        let (s, budgets) = run(100, |_| 5, f64::INFINITY, true);
        assert_eq!(budgets, [92, 79, 74]);
        assert_eq!((s.theta, s.iterations, s.restarts, s.newton_steps), (vec![38.0], 15, 2, 8));
        assert_eq!(s.evaluations, 3 * 12 + 11 * 3 + 8 * 4);
    }

    /// A budget of 10, every iteration used: 5 go to L-BFGS; where no Newton step helps, each
    /// restart gets one iteration (the budget left is within the reserve); where Newton steps
    /// help, they take the other 5 and the fit stops there, not converged.
    #[test]
    fn the_budget_bounds_iterations_and_newton_steps_together() {
        let (s, budgets) = run(10, |budget| budget, f64::INFINITY, false);
        assert_eq!(budgets, [5, 1, 1]);
        assert_eq!((s.iterations, s.restarts, s.newton_steps), (7, 2, 0));
        let (s, budgets) = run(10, |budget| budget, f64::INFINITY, true);
        assert_eq!(budgets, [5]);
        assert_eq!((s.iterations, s.restarts, s.newton_steps, s.theta), (5, 0, 5, vec![15.0]));
        // The budget spent by L-BFGS alone: no Newton step, no restart.
        let (s, budgets) = run(2, |_| 2, f64::INFINITY, true);
        assert_eq!((budgets, s.restarts, s.newton_steps), (vec![1], 0, 0));
    }

    /// A direction left undetermined settles the fit: Newton is never called, nor L-BFGS again.
    #[test]
    fn an_undetermined_direction_stops_the_schedule() {
        let newton_calls = RefCell::new(0);
        let s = schedule(
            100,
            vec![0.0],
            |theta, _| Ok((theta.to_vec(), 3, 7)),
            |_| Ok(curvature(false, true, 2)),
            |theta, _| {
                *newton_calls.borrow_mut() += 1;
                Ok(Some((theta.to_vec(), 1)))
            },
        )
        .unwrap();
        assert_eq!((s.iterations, s.evaluations, s.restarts, s.newton_steps), (3, 9, 0, 0));
        assert_eq!(*newton_calls.borrow(), 0);
        let failed = schedule(
            100,
            vec![0.0],
            |theta, _| Ok((theta.to_vec(), 3, 7)),
            |_| Err(OfflineError::Solver("curvature".into())),
            |_, _| Ok(None),
        );
        assert!(matches!(failed, Err(OfflineError::Solver(m)) if m == "curvature"));
    }

    /// A Newton step counts every evaluation of the cost, the one at theta included; without a
    /// step it evaluates nothing; a cost that cannot be evaluated at theta is an error.
    #[test]
    fn a_newton_step_counts_its_evaluations() {
        let calls = RefCell::new(0);
        let cost = |x: &[f64]| {
            *calls.borrow_mut() += 1;
            Ok((x[0] - 1.0).powi(2))
        };
        // At 0 (cost 1), then 8, 4, 2 and 1 (cost 0): 5 evaluations.
        assert_eq!(newton(&[0.0], Some(&[-8.0]), cost).unwrap(), Some((vec![1.0], 5)));
        assert_eq!(*calls.borrow(), 5);
        assert_eq!(newton(&[0.0], None, cost).unwrap(), None);
        assert_eq!(*calls.borrow(), 5);
        let fails = newton(&[0.0], Some(&[-8.0]), |_| Err(OfflineError::Solver("cost".into())));
        assert!(matches!(fails, Err(OfflineError::Solver(m)) if m == "cost"));
    }

    /// From 0 with a step of -8 against (x - 1)^2 at 1: lengths 1, 1/2, 1/4 land on 8, 4, 2
    /// (costs 49, 9, 1: none below 1), 1/8 on the minimum.
    #[test]
    fn a_backtrack_halves_the_step_until_the_cost_falls() {
        let tried = RefCell::new(Vec::new());
        let cost = |x: &[f64]| {
            tried.borrow_mut().push(x[0]);
            Some((x[0] - 1.0).powi(2))
        };
        assert_eq!(backtrack(&[0.0], &[-8.0], 1.0, cost), Some((vec![1.0], 0.0, 4)));
        assert_eq!(*tried.borrow(), [8.0, 4.0, 2.0, 1.0]);
        // A cost equal to the start's is not a decrease; one that cannot be evaluated is passed over.
        let costs = |x: &[f64]| {
            if x[0] == 8.0 {
                Some(1.0)
            } else if x[0] == 4.0 {
                None
            } else {
                Some(0.5)
            }
        };
        assert_eq!(backtrack(&[0.0], &[-8.0], 1.0, costs), Some((vec![2.0], 0.5, 3)));
        // Twenty tries, then none.
        let calls = RefCell::new(0);
        let never = |_: &[f64]| {
            *calls.borrow_mut() += 1;
            Some(2.0)
        };
        assert_eq!(backtrack(&[0.0], &[-8.0], 1.0, never), None);
        assert_eq!(*calls.borrow(), 20);
    }
}
