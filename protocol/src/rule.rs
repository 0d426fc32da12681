//! The event rules a scenario can name (`trigger.rule`), one line each in
//! [`trigger_rules!`](crate::trigger_rules): the table writes [`TriggerRule`] here and the
//! gate's constructor in `trigger::rules`, so a new rule is its module there and one line
//! in the table. No maths lives here: the rules are in the `trigger` crate, one module each.

use crate::kinds::named_kinds;

/// Every event rule (SPEC §3), one line each: the variant, its name in a scenario and on
/// the command line, and the type in `trigger::rules` that implements it. The table calls
/// `$then!` with its lines, so each crate writes what it needs from them once.
#[macro_export]
macro_rules! trigger_rules {
    ($then:ident) => {
        $then! {
            /// Time-varying threshold, eq. (35): |e| ≥ ν|u| + r1.
            Relative = "relative" => relative::Relative,
            /// Fixed threshold (the paper's Fig. 9 comparison): |e| ≥ m.
            Fixed = "fixed" => fixed::Fixed,
            /// Every sample is sent (the baseline).
            Periodic = "periodic" => periodic::Periodic,
            /// Relative below a magnitude of u, fixed above it (Xing et al., IEEE TAC 2017):
            /// |e| ≥ ν|u| + r1 while |u| < D, |e| ≥ m_D once |u| ≥ D.
            Switching = "switching" => switching::Switching,
            /// The relative rule's margin integrated into an internal variable η ≥ 0 (Girard,
            /// IEEE TAC 2015): an event only once η + θ·margin < 0, so η's credit lets |e| pass
            /// the static threshold for a while.
            Dynamic = "dynamic" => dynamic::Dynamic,
        }
    };
}

macro_rules! rule_kinds {
    ($( $(#[$doc:meta])* $Variant:ident = $name:literal => $module:ident :: $Type:ident ),+ $(,)?) => {
        named_kinds! {
            /// Which event rule the gate applies (SPEC §3).
            pub enum TriggerRule is "an event rule" {
                $( $(#[$doc])* $Variant = $name ),+
            }
        }
    };
}

trigger_rules!(rule_kinds);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rules_are_named_as_the_scenarios_write_them() {
        use TriggerRule::*;
        for (name, rule) in [
            ("relative", Relative),
            ("fixed", Fixed),
            ("periodic", Periodic),
            ("switching", Switching),
            ("dynamic", Dynamic),
        ] {
            assert_eq!(name.parse::<TriggerRule>(), Ok(rule));
            assert_eq!(rule.to_string(), name);
        }
        let err = "Fixed".parse::<TriggerRule>().unwrap_err();
        assert!(
            err.starts_with("'Fixed' is not an event rule: one of relative, fixed, periodic, switching, dynamic"),
            "{err}"
        );
    }
}
