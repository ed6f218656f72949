//! Faults a real controller meets, injected between the simulation and the controller
//! (`sim-harness --fault KIND=LEVEL`, several at once): what the controller senses and what the
//! actuators apply.
//!
//! Sensor faults act in this order on the true observation: stuck sensors, noise, delay, then
//! non-finite readings. Actuator faults act in this order on the commanded action: delay, dropped
//! steps, saturation. The scripted experts read the simulator's state rather than the
//! observation, so only actuator faults reach them.

use std::collections::VecDeque;
use std::fmt;
use std::str::FromStr;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// One fault and its level.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fault {
    /// Gaussian noise of this std added to every observation dimension.
    ObsNoise(f64),
    /// The controller senses the observation of this many steps ago (the first one until then).
    ObsDelay(usize),
    /// The actuators apply the command of this many steps ago (zero torque until then).
    ActionDelay(usize),
    /// Each control step is dropped with this probability: the actuators hold the last applied
    /// action.
    Drop(f64),
    /// Each step, with this probability, one random observation dimension reads NaN or +-Inf.
    NonFinite(f64),
    /// This many observation dimensions, picked per episode, hold their first reading.
    Stuck(usize),
    /// The actuators clip commands to [-level, level] (level in (0, 1]).
    Saturation(f64),
}

impl Fault {
    /// The names `--fault` accepts, with what their level means.
    pub const KINDS: &'static str = "obs-noise=SIGMA, obs-delay=STEPS, action-delay=STEPS, \
         drop=PROBABILITY, nan=PROBABILITY, stuck=DIMENSIONS, saturation=LEVEL";
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Fault::ObsNoise(s) => write!(f, "obs-noise={s}"),
            Fault::ObsDelay(k) => write!(f, "obs-delay={k}"),
            Fault::ActionDelay(k) => write!(f, "action-delay={k}"),
            Fault::Drop(p) => write!(f, "drop={p}"),
            Fault::NonFinite(p) => write!(f, "nan={p}"),
            Fault::Stuck(n) => write!(f, "stuck={n}"),
            Fault::Saturation(l) => write!(f, "saturation={l}"),
        }
    }
}

impl FromStr for Fault {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let (kind, level) = s
            .split_once('=')
            .ok_or_else(|| format!("fault '{s}': expected KIND=LEVEL, one of {}", Fault::KINDS))?;
        let number = |what: &str, ok: &dyn Fn(f64) -> bool| -> Result<f64, String> {
            match level.parse::<f64>() {
                Ok(v) if v.is_finite() && ok(v) => Ok(v),
                _ => Err(format!(
                    "fault '{kind}': expected {what} as its level, found '{level}'"
                )),
            }
        };
        let count = |what: &str| -> Result<usize, String> {
            level.parse::<usize>().map_err(|_| {
                format!("fault '{kind}': expected {what} as its level, found '{level}'")
            })
        };
        let probability = "a probability in [0, 1]";
        match kind {
            "obs-noise" => number("a standard deviation >= 0", &|v| v >= 0.0).map(Fault::ObsNoise),
            "obs-delay" => count("a whole number of steps").map(Fault::ObsDelay),
            "action-delay" => count("a whole number of steps").map(Fault::ActionDelay),
            "drop" => number(probability, &|v| (0.0..=1.0).contains(&v)).map(Fault::Drop),
            "nan" => number(probability, &|v| (0.0..=1.0).contains(&v)).map(Fault::NonFinite),
            "stuck" => count("a whole number of observation dimensions").map(Fault::Stuck),
            "saturation" => {
                number("a level in (0, 1]", &|v| v > 0.0 && v <= 1.0).map(Fault::Saturation)
            }
            _ => Err(format!(
                "fault kind '{kind}' is unknown: expected one of {}",
                Fault::KINDS
            )),
        }
    }
}

/// What the faults did over an evaluation (the `--json` report's `faults` field).
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct FaultReport {
    /// The faults, as given to `--fault`.
    pub injected: Vec<String>,
    /// Control steps dropped (the actuators held the last applied action).
    pub dropped_steps: usize,
    /// Steps whose sensed observation held a NaN or an infinity.
    pub nonfinite_observations: usize,
    /// Steps where the controller refused the sensed observation and the controller's fallback,
    /// holding its last command, acted instead (the runtime refuses non-finite inputs).
    pub fallbacks: usize,
}

/// The faults' state over one episode.
pub struct FaultState {
    faults: Vec<Fault>,
    rng: ChaCha8Rng,
    seen: VecDeque<Vec<f64>>,
    commanded: VecDeque<Vec<f64>>,
    applied: Vec<f64>,
    stuck: Vec<(usize, f64)>,
    /// Counters over every episode so far.
    pub report: FaultReport,
}

impl FaultState {
    /// Faults for an env with `action_dim` actuators; each kind at most once.
    pub fn new(faults: Vec<Fault>, action_dim: usize) -> Result<Self, String> {
        for (i, f) in faults.iter().enumerate() {
            if faults[..i]
                .iter()
                .any(|g| std::mem::discriminant(g) == std::mem::discriminant(f))
            {
                let kind = f.to_string();
                let kind = kind.split('=').next().unwrap_or_default();
                return Err(format!(
                    "fault '{kind}' given twice: expected each kind at most once"
                ));
            }
        }
        Ok(FaultState {
            report: FaultReport {
                injected: faults.iter().map(|f| f.to_string()).collect(),
                ..Default::default()
            },
            faults,
            rng: rand::SeedableRng::seed_from_u64(0),
            seen: VecDeque::new(),
            commanded: VecDeque::new(),
            applied: vec![0.0; action_dim],
            stuck: Vec::new(),
        })
    }

    /// Whether any fault is configured.
    pub fn is_empty(&self) -> bool {
        self.faults.is_empty()
    }

    /// Episode start: the episode's own fault stream, empty delay lines, zero torque, and the
    /// stuck dimensions picked and frozen at `obs`.
    pub fn reset(&mut self, rng: ChaCha8Rng, obs: &[f64]) {
        self.rng = rng;
        self.seen.clear();
        self.commanded.clear();
        self.applied.iter_mut().for_each(|a| *a = 0.0);
        self.stuck.clear();
        let n = self.count(|f| match f {
            Fault::Stuck(n) => Some(n),
            _ => None,
        });
        // Distinct dimensions: a partial Fisher-Yates shuffle.
        let mut dims: Vec<usize> = (0..obs.len()).collect();
        for i in 0..n.min(obs.len()) {
            let j = self.rng.random_range(i..dims.len());
            dims.swap(i, j);
            self.stuck.push((dims[i], obs[dims[i]]));
        }
    }

    fn count(&self, pick: impl Fn(Fault) -> Option<usize>) -> usize {
        self.faults.iter().find_map(|&f| pick(f)).unwrap_or(0)
    }

    fn level(&self, pick: impl Fn(Fault) -> Option<f64>) -> Option<f64> {
        self.faults.iter().find_map(|&f| pick(f))
    }

    /// Writes what the controller senses of the true observation `obs` into `out`.
    pub fn sense(&mut self, obs: &[f64], out: &mut Vec<f64>) {
        let mut o = obs.to_vec();
        for &(d, v) in &self.stuck {
            o[d] = v;
        }
        if let Some(sigma) = self.level(|f| match f {
            Fault::ObsNoise(s) => Some(s),
            _ => None,
        }) {
            for x in o.iter_mut() {
                let z: f64 = StandardNormal.sample(&mut self.rng);
                *x += sigma * z;
            }
        }
        let delay = self.count(|f| match f {
            Fault::ObsDelay(k) => Some(k),
            _ => None,
        });
        self.seen.push_back(o);
        while self.seen.len() > delay + 1 {
            self.seen.pop_front();
        }
        out.clone_from(&self.seen[0]);
        if let Some(p) = self.level(|f| match f {
            Fault::NonFinite(p) => Some(p),
            _ => None,
        }) && self.rng.random_bool(p)
        {
            let d = self.rng.random_range(0..out.len());
            out[d] = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY][self.rng.random_range(0..3)];
        }
        if out.iter().any(|x| !x.is_finite()) {
            self.report.nonfinite_observations += 1;
        }
    }

    /// Writes what the actuators apply of the command `commanded` into `out`.
    pub fn actuate(&mut self, commanded: &[f64], out: &mut [f64]) {
        let delay = self.count(|f| match f {
            Fault::ActionDelay(k) => Some(k),
            _ => None,
        });
        self.commanded.push_back(commanded.to_vec());
        let arrived = if self.commanded.len() > delay {
            self.commanded.pop_front()
        } else {
            None
        };
        let dropped = self
            .level(|f| match f {
                Fault::Drop(p) => Some(p),
                _ => None,
            })
            .is_some_and(|p| self.rng.random_bool(p));
        if dropped {
            self.report.dropped_steps += 1;
        } else if let Some(a) = arrived {
            self.applied.copy_from_slice(&a);
        }
        let limit = self
            .level(|f| match f {
                Fault::Saturation(l) => Some(l),
                _ => None,
            })
            .unwrap_or(f64::INFINITY);
        for (o, a) in out.iter_mut().zip(&self.applied) {
            *o = a.clamp(-limit, limit);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn state(faults: &[&str], obs: &[f64]) -> FaultState {
        let f = faults.iter().map(|s| s.parse().unwrap()).collect();
        let mut st = FaultState::new(f, 2).unwrap();
        st.reset(ChaCha8Rng::seed_from_u64(1), obs);
        st
    }

    #[test]
    fn noise_changes_every_dimension() {
        let mut st = state(&["obs-noise=0.5"], &[1.0, 2.0, 3.0]);
        let mut out = Vec::new();
        st.sense(&[1.0, 2.0, 3.0], &mut out);
        assert!(
            out.iter().zip([1.0, 2.0, 3.0]).all(|(a, b)| *a != b),
            "{out:?}"
        );
    }

    #[test]
    fn observation_delay_senses_the_reading_k_steps_ago() {
        let mut st = state(&["obs-delay=2"], &[0.0]);
        let mut out = Vec::new();
        let mut seen = Vec::new();
        for t in 0..5 {
            st.sense(&[t as f64], &mut out);
            seen.push(out[0]);
        }
        assert_eq!(seen, [0.0, 0.0, 0.0, 1.0, 2.0]);
    }

    #[test]
    fn action_delay_applies_the_command_k_steps_ago_after_zero_torque() {
        let mut st = state(&["action-delay=1"], &[0.0]);
        let mut out = [9.0; 2];
        let mut applied = Vec::new();
        for t in 1..4 {
            st.actuate(&[t as f64 / 10.0, -(t as f64) / 10.0], &mut out);
            applied.push(out);
        }
        assert_eq!(applied, [[0.0, 0.0], [0.1, -0.1], [0.2, -0.2]]);
    }

    #[test]
    fn dropped_steps_hold_the_last_applied_action() {
        let mut st = state(&["drop=1"], &[0.0]);
        let mut out = [9.0; 2];
        st.actuate(&[0.5, 0.5], &mut out);
        assert_eq!(out, [0.0, 0.0]);
        assert_eq!(st.report.dropped_steps, 1);
        let mut st = state(&["drop=0"], &[0.0]);
        st.actuate(&[0.5, 0.5], &mut out);
        assert_eq!(out, [0.5, 0.5]);
        // About half of the steps at p = 0.5.
        let mut st = state(&["drop=0.5"], &[0.0]);
        for _ in 0..1000 {
            st.actuate(&[0.5, 0.5], &mut out);
        }
        assert!(
            (400..600).contains(&st.report.dropped_steps),
            "{}",
            st.report.dropped_steps
        );
    }

    #[test]
    fn saturation_clips_the_applied_action() {
        let mut st = state(&["saturation=0.3"], &[0.0]);
        let mut out = [0.0; 2];
        st.actuate(&[1.0, -0.2], &mut out);
        assert_eq!(out, [0.3, -0.2]);
    }

    #[test]
    fn stuck_sensors_hold_their_first_reading() {
        let mut st = state(&["stuck=2"], &[1.0, 2.0, 3.0, 4.0]);
        let mut out = Vec::new();
        st.sense(&[10.0, 20.0, 30.0, 40.0], &mut out);
        let held: Vec<usize> = (0..4).filter(|&d| out[d] == (d + 1) as f64).collect();
        assert_eq!(held.len(), 2, "{out:?}");
        assert!((0..4).all(|d| out[d] == (d + 1) as f64 || out[d] == 10.0 * (d + 1) as f64));
    }

    #[test]
    fn nonfinite_readings_are_injected_and_counted() {
        let mut st = state(&["nan=1"], &[0.0; 3]);
        let mut out = Vec::new();
        for _ in 0..10 {
            st.sense(&[1.0, 2.0, 3.0], &mut out);
            assert_eq!(out.iter().filter(|x| !x.is_finite()).count(), 1, "{out:?}");
        }
        assert_eq!(st.report.nonfinite_observations, 10);
        let mut st = state(&["nan=0"], &[0.0; 3]);
        st.sense(&[1.0, 2.0, 3.0], &mut out);
        assert_eq!(out, [1.0, 2.0, 3.0]);
    }

    #[test]
    fn rejects_malformed_faults() {
        for (spec, msg) in [
            ("drop", "expected KIND=LEVEL"),
            ("wobble=1", "fault kind 'wobble' is unknown"),
            (
                "drop=1.5",
                "expected a probability in [0, 1] as its level, found '1.5'",
            ),
            ("nan=-0.1", "expected a probability in [0, 1]"),
            ("obs-noise=-1", "expected a standard deviation >= 0"),
            ("obs-noise=NaN", "expected a standard deviation >= 0"),
            (
                "obs-delay=1.5",
                "expected a whole number of steps as its level, found '1.5'",
            ),
            ("saturation=0", "expected a level in (0, 1]"),
            (
                "stuck=x",
                "expected a whole number of observation dimensions",
            ),
        ] {
            let e = spec.parse::<Fault>().unwrap_err();
            assert!(e.contains(msg), "{spec}: {e}");
        }
        let twice = vec![Fault::Drop(0.1), Fault::Drop(0.2)];
        let e = FaultState::new(twice, 2).err().unwrap();
        assert_eq!(
            e,
            "fault 'drop' given twice: expected each kind at most once"
        );
    }

    #[test]
    fn faults_print_as_they_parse() {
        for spec in [
            "obs-noise=0.05",
            "obs-delay=2",
            "action-delay=1",
            "drop=0.1",
            "nan=0.01",
        ] {
            assert_eq!(spec.parse::<Fault>().unwrap().to_string(), spec);
        }
    }
}
