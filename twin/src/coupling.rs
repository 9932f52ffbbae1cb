//! Coupling limits: how much combined command the skin takes from actuators that pull against
//! each other, or that load the same region of silicone.
//!
//! Two kinds of rule, both on each actuator's *excursion*: how far its normalised goal lies beyond
//! its neutral toward its maximum, as a fraction of that way (`(goal - neutral) / (1 - neutral)`,
//! 0 at or below neutral, 1 at the calibrated maximum). With the coupled actuators all resting at
//! their minimum (brows, lips, jaw), the excursion is the normalised command itself; defining it
//! from neutral keeps the rules meaning the same under any calibration, including the wider one
//! a calibration sweep uses.
//! - an [`AntagonisticPair`]: two actuators that pull the same patch of skin in opposite
//!   directions (a brow lowerer and a brow raiser, a lip-corner puller and depressor). Driving both
//!   to their maximum stretches the skin between them; their goals may sum to at most `max_sum`.
//! - a [`RegionBudget`]: the sum of the goals of every actuator acting on one region (the lips,
//!   the brows) is at most `max_sum`.
//!
//! [`CouplingLimits::apply`] is what [`crate::Safe`] runs on every command after range clamping:
//! the actuators *named in the command* are scaled down (proportionally, toward 0) until every
//! rule holds; goals the command does not touch are kept, since changing an actuator the caller did
//! not command would be a surprise. Every change is reported as a [`Clamped`] with the rule's name.
//!
//! The default table ([`CouplingLimits::default`]) is typed here, naming actuators of
//! `facetwin_mjcf::actuators`; it belongs in the robot description (TOML) and will move there.
//! Every rule holds at the neutral pose (all the coupled actuators rest at 0).

use facetwin_mjcf::actuators::{ACTUATOR_COUNT, actuator_by_name};

use crate::bus::Clamped;
use crate::error::{Result, TwinError};

/// Two actuators that pull against each other; their normalised goals sum to at most `max_sum`.
#[derive(Clone, Debug, PartialEq)]
pub struct AntagonisticPair {
    pub a: &'static str,
    pub b: &'static str,
    pub max_sum: f64,
}

/// Actuators acting on one region of skin; their normalised goals sum to at most `max_sum`.
#[derive(Clone, Debug, PartialEq)]
pub struct RegionBudget {
    pub region: &'static str,
    pub members: Vec<&'static str>,
    pub max_sum: f64,
}

/// The coupling rules the safety layer enforces.
#[derive(Clone, Debug, PartialEq)]
pub struct CouplingLimits {
    pub pairs: Vec<AntagonisticPair>,
    pub regions: Vec<RegionBudget>,
}

/// One rule, resolved to actuator indices.
struct Rule {
    name: String,
    members: Vec<usize>,
    max_sum: f64,
}

fn pair(a: &'static str, b: &'static str) -> AntagonisticPair {
    AntagonisticPair { a, b, max_sum: 1.0 }
}

impl Default for CouplingLimits {
    /// At most 1.0 of combined command on each antagonistic pair; the lips at most 4.0 over their
    /// eleven actuators, the brows at most 3.0 over their six.
    fn default() -> Self {
        let pairs = [
            ("brow_lower_l", "brow_inner_raise_l"),
            ("brow_lower_r", "brow_inner_raise_r"),
            ("brow_lower_l", "brow_outer_raise_l"),
            ("brow_lower_r", "brow_outer_raise_r"),
            ("lip_corner_pull_l", "lip_corner_depress_l"),
            ("lip_corner_pull_r", "lip_corner_depress_r"),
            ("lip_stretch_l", "lip_pucker_l"),
            ("lip_stretch_r", "lip_pucker_r"),
            ("lower_lip_depress", "chin_raise"),
            ("jaw_open", "lip_press"),
        ]
        .into_iter()
        .map(|(a, b)| pair(a, b))
        .collect();
        let regions = vec![
            RegionBudget {
                region: "lips",
                members: vec![
                    "lip_corner_pull_l",
                    "lip_corner_pull_r",
                    "lip_corner_depress_l",
                    "lip_corner_depress_r",
                    "lip_stretch_l",
                    "lip_stretch_r",
                    "lip_pucker_l",
                    "lip_pucker_r",
                    "upper_lip_raise",
                    "lower_lip_depress",
                    "lip_press",
                ],
                max_sum: 4.0,
            },
            RegionBudget {
                region: "brows",
                members: vec![
                    "brow_inner_raise_l",
                    "brow_inner_raise_r",
                    "brow_outer_raise_l",
                    "brow_outer_raise_r",
                    "brow_lower_l",
                    "brow_lower_r",
                ],
                max_sum: 3.0,
            },
        ];
        Self { pairs, regions }
    }
}

impl CouplingLimits {
    /// No rules.
    pub fn none() -> Self {
        Self {
            pairs: vec![],
            regions: vec![],
        }
    }

    /// Checks that every name exists and every budget is finite and non-negative.
    pub fn validate(&self) -> Result<()> {
        self.rules().map(|_| ())
    }

    fn rules(&self) -> Result<Vec<Rule>> {
        let index = |name: &str| {
            actuator_by_name(name)
                .map(|s| s.index)
                .ok_or_else(|| TwinError::UnknownActuator {
                    name: name.to_owned(),
                })
        };
        let mut rules = vec![];
        for p in &self.pairs {
            rules.push(Rule {
                name: format!("antagonistic pair {} + {} <= {}", p.a, p.b, p.max_sum),
                members: vec![index(p.a)?, index(p.b)?],
                max_sum: p.max_sum,
            });
        }
        for r in &self.regions {
            rules.push(Rule {
                name: format!("region {} budget <= {}", r.region, r.max_sum),
                members: r.members.iter().map(|m| index(m)).collect::<Result<_>>()?,
                max_sum: r.max_sum,
            });
        }
        if let Some(r) = rules
            .iter()
            .find(|r| !(r.max_sum.is_finite() && r.max_sum >= 0.0))
        {
            return Err(TwinError::BadCoupling {
                rule: r.name.clone(),
                reason: "the budget must be finite and non-negative".into(),
            });
        }
        Ok(rules)
    }

    /// Enforces the rules on `goals` (normalised, one per actuator: the goals after this command;
    /// `neutral`: the normalised neutral pose). Only indices with `commanded[i]` set are changed.
    /// Returns what was changed, by rule.
    pub fn apply(
        &self,
        goals: &mut [f64; ACTUATOR_COUNT],
        neutral: &[f64; ACTUATOR_COUNT],
        commanded: &[bool; ACTUATOR_COUNT],
    ) -> Result<Vec<Clamped>> {
        let rules = self.rules()?;
        let before = *goals;
        let way = |i: usize| (1.0 - neutral[i]).max(0.0);
        let mut exc: [f64; ACTUATOR_COUNT] = std::array::from_fn(|i| {
            if way(i) > 0.0 {
                ((goals[i] - neutral[i]) / way(i)).max(0.0)
            } else {
                0.0
            }
        });
        let mut reasons: [Option<String>; ACTUATOR_COUNT] = std::array::from_fn(|_| None);
        // Scaling for one rule can only lower values, so a few passes settle every rule.
        for _ in 0..4 {
            let mut changed = false;
            for r in &rules {
                let total: f64 = r.members.iter().map(|&i| exc[i]).sum();
                if total <= r.max_sum + 1e-12 {
                    continue;
                }
                let fixed: f64 = r
                    .members
                    .iter()
                    .filter(|&&i| !commanded[i])
                    .map(|&i| exc[i])
                    .sum();
                let free = total - fixed;
                if free <= 0.0 {
                    continue; // only untouched goals exceed it: nothing this command may change
                }
                let room = (r.max_sum - fixed).max(0.0);
                let scale = room / free;
                for &i in r.members.iter().filter(|&&i| commanded[i]) {
                    if exc[i] > 0.0 {
                        exc[i] *= scale;
                        goals[i] = neutral[i] + exc[i] * way(i);
                        reasons[i] = Some(r.name.clone());
                        changed = true;
                    }
                }
            }
            if !changed {
                break;
            }
        }
        Ok((0..ACTUATOR_COUNT)
            .filter(|&i| goals[i] != before[i])
            .map(|i| Clamped {
                index: i,
                name: facetwin_mjcf::actuators::ACTUATORS[i].name.to_owned(),
                requested: before[i],
                applied: goals[i],
                rule: reasons[i].clone().unwrap_or_default(),
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibration::Calibration;

    fn idx(name: &str) -> usize {
        actuator_by_name(name)
            .map(|s| s.index)
            .unwrap_or(usize::MAX)
    }

    #[test]
    fn default_table_names_real_actuators_and_holds_at_neutral() {
        let c = CouplingLimits::default();
        c.validate().unwrap();
        let neutral = Calibration::nominal().neutral_command();
        let mut goals = neutral;
        let clamped = c
            .apply(&mut goals, &neutral, &[true; ACTUATOR_COUNT])
            .unwrap();
        assert!(clamped.is_empty(), "{clamped:?}");
    }

    #[test]
    fn antagonistic_pair_driven_to_max_is_scaled_to_its_budget() {
        let c = CouplingLimits::default();
        let mut goals = [0.0; ACTUATOR_COUNT];
        let mut commanded = [false; ACTUATOR_COUNT];
        for n in ["brow_lower_l", "brow_inner_raise_l"] {
            goals[idx(n)] = 1.0;
            commanded[idx(n)] = true;
        }
        let clamped = c
            .apply(&mut goals, &[0.0; ACTUATOR_COUNT], &commanded)
            .unwrap();
        let sum = goals[idx("brow_lower_l")] + goals[idx("brow_inner_raise_l")];
        assert!((sum - 1.0).abs() < 1e-9, "{sum}");
        assert_eq!(clamped.len(), 2);
        assert!(clamped[0].rule.contains("antagonistic"), "{:?}", clamped[0]);
    }

    #[test]
    fn untouched_partner_keeps_its_goal_and_the_commanded_one_yields() {
        let c = CouplingLimits::default();
        let mut goals = [0.0; ACTUATOR_COUNT];
        goals[idx("lip_corner_pull_r")] = 0.7; // from an earlier command
        goals[idx("lip_corner_depress_r")] = 0.9;
        let mut commanded = [false; ACTUATOR_COUNT];
        commanded[idx("lip_corner_depress_r")] = true;
        c.apply(&mut goals, &[0.0; ACTUATOR_COUNT], &commanded)
            .unwrap();
        assert_eq!(goals[idx("lip_corner_pull_r")], 0.7);
        assert!((goals[idx("lip_corner_depress_r")] - 0.3).abs() < 1e-9);
    }

    #[test]
    fn region_budget_limits_the_sum_over_the_region() {
        let c = CouplingLimits {
            pairs: vec![],
            ..CouplingLimits::default()
        };
        let mut goals = [0.0; ACTUATOR_COUNT];
        let mut commanded = [false; ACTUATOR_COUNT];
        for n in &c.regions[0].members {
            goals[idx(n)] = 1.0;
            commanded[idx(n)] = true;
        }
        c.apply(&mut goals, &[0.0; ACTUATOR_COUNT], &commanded)
            .unwrap();
        let sum: f64 = c.regions[0].members.iter().map(|n| goals[idx(n)]).sum();
        assert!(sum <= 4.0 + 1e-9, "{sum}");
        assert!(sum > 3.99, "{sum}");
    }

    #[test]
    fn excursion_counts_from_neutral_so_a_wider_calibration_keeps_the_rule() {
        // A sweep calibration maps neutral to 0.1: one actuator at its maximum with its partner at
        // neutral is still within the pair's budget.
        let c = CouplingLimits::default();
        let neutral = [0.1; ACTUATOR_COUNT];
        let mut goals = neutral;
        let mut commanded = [false; ACTUATOR_COUNT];
        goals[idx("brow_inner_raise_l")] = 1.0;
        commanded[idx("brow_inner_raise_l")] = true;
        assert!(
            c.apply(&mut goals, &neutral, &commanded)
                .unwrap()
                .is_empty()
        );
        // Both at maximum: scaled to half the way each.
        goals[idx("brow_lower_l")] = 1.0;
        commanded[idx("brow_lower_l")] = true;
        c.apply(&mut goals, &neutral, &commanded).unwrap();
        assert!(
            (goals[idx("brow_lower_l")] - 0.55).abs() < 1e-9,
            "{goals:?}"
        );
    }

    #[test]
    fn unknown_names_and_bad_budgets_are_refused() {
        let mut c = CouplingLimits::none();
        c.pairs.push(AntagonisticPair {
            a: "brow_lower_l",
            b: "no_such",
            max_sum: 1.0,
        });
        assert!(matches!(
            c.validate(),
            Err(TwinError::UnknownActuator { .. })
        ));
        let mut c = CouplingLimits::none();
        c.pairs.push(AntagonisticPair {
            a: "brow_lower_l",
            b: "brow_lower_r",
            max_sum: f64::NAN,
        });
        assert!(matches!(c.validate(), Err(TwinError::BadCoupling { .. })));
    }
}
