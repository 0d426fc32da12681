//! The scenario overrides of the command line, each defined once, as ripgrep's
//! `flags/defs.rs` does: its flag (the field's name in kebab case), its help, its parser,
//! the scenario key it sets (named in its help from the same words) and how a launcher
//! passes it on to the processes it starts ([`Overrides::to_args`]).

use protocol::config::{RawScenario, TriggerRule};
use protocol::law::LawKind;

use crate::cli::one_of;

/// Writes [`Overrides`] from its table: one line an override, `field: type, "help",
/// [clap attributes] => scenario.key;` (the help ends with the key it sets).
macro_rules! overrides {
    ($(
        $field:ident: $ty:ty, $help:literal, [$($arg:tt)*] => $($key:ident).+;
    )*) => {
        /// Command-line overrides shared by `sim` and every process of the stack, so one
        /// flag means the same thing everywhere.
        #[derive(Debug, Clone, Default, PartialEq, clap::Args)]
        pub struct Overrides {
            $(
                #[doc = $help]
                #[arg(long, help = concat!($help, " [file: ", stringify!($($key).+), "]"), $($arg)*)]
                pub $field: Option<$ty>,
            )*
        }

        impl Overrides {
            /// Applies the command-line overrides on top of the file's values.
            pub fn apply(&self, raw: &mut RawScenario) {
                $(
                    if let Some(v) = self.$field.clone() {
                        raw.$($key).+ = v;
                    }
                )*
            }

            /// Each override given: its field's name and its value as the flag takes it.
            fn given(&self) -> Vec<(&'static str, String)> {
                let mut given = Vec::new();
                $(
                    if let Some(v) = &self.$field {
                        given.push((stringify!($field), v.to_string()));
                    }
                )*
                given
            }
        }
    };
}

overrides! {
    tc: f64, "Predefined-time constant Tc, s (settling bound 2·Tc)",
        [value_name = "S", allow_hyphen_values = true] => controller.tc_s;
    rule: TriggerRule, "Event rule", [value_parser = one_of::<TriggerRule>(&TriggerRule::NAMES)] => trigger.rule;
    law: LawKind, "The law that computes ψ", [value_parser = one_of::<LawKind>(&LawKind::NAMES)] => controller.law;
    threshold: f64, "Fixed-rule threshold m, N·m",
        [value_name = "NM", allow_hyphen_values = true] => trigger.fixed_threshold_nm;
    duration: f64, "Run length, s", [value_name = "S", allow_hyphen_values = true] => simulation.duration_s;
    sample_period: f64, "Sample period h, s",
        [value_name = "S", allow_hyphen_values = true] => simulation.sample_period_s;
    substeps: u32, "RK4 sub-steps per sample", [value_name = "N"] => simulation.rk4_substeps;
    q0: f64, "Initial joint angle q(0), rad", [value_name = "RAD", allow_hyphen_values = true] => initial.q_rad;
    q_dot0: f64, "Initial joint velocity q'(0), rad/s",
        [value_name = "RAD_S", allow_hyphen_values = true] => initial.q_dot_rad_s;
    restart_wait_s: f64,
        "How long the plant waits at the safe action for a restarted controller, s; 0: a lost controller ends the run",
        [value_name = "S", allow_hyphen_values = true] => safety.restart_wait_s;
}

impl Overrides {
    /// The flags that give a child process these overrides, as this process was given
    /// them (a number in its shortest round-trip form, so the child reads the same f64).
    pub fn to_args(&self) -> Vec<String> {
        use clap::Args;
        let cmd = Self::augment_args(clap::Command::new("overrides"));
        self.given()
            .into_iter()
            .flat_map(|(id, value)| {
                let long = cmd.get_arguments().find(|a| a.get_id() == id).and_then(|a| a.get_long()).unwrap_or(id);
                [format!("--{long}"), value]
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(flatten)]
        o: Overrides,
    }

    #[test]
    fn what_a_launcher_passes_on_parses_back_to_the_same_overrides() {
        let o = Overrides {
            tc: Some(0.1 + 0.2),
            rule: Some(TriggerRule::Fixed),
            law: Some(LawKind::Pid),
            threshold: Some(1e-300),
            duration: Some(2.5),
            sample_period: Some(3e-4),
            substeps: Some(7),
            q0: Some(-0.5),
            q_dot0: Some(-1e-9),
            restart_wait_s: Some(0.0),
        };
        let args = o.to_args();
        assert!(args.contains(&"--q-dot0".to_owned()) && args.contains(&"--sample-period".to_owned()), "{args:?}");
        let back = Cli::try_parse_from(std::iter::once("x".to_owned()).chain(args.clone())).map_err(|e| e.to_string());
        assert_eq!(back.map(|c| c.o), Ok(o), "{args:?}");
        assert!(Overrides::default().to_args().is_empty());
    }

    #[test]
    fn each_override_sets_the_key_its_help_names() {
        use clap::CommandFactory;
        let cmd = Cli::command();
        let help = |id: &str| {
            cmd.get_arguments().find(|a| a.get_id() == id).and_then(|a| a.get_help()).map(|h| h.to_string()).unwrap()
        };
        assert!(help("tc").ends_with("[file: controller.tc_s]"), "{}", help("tc"));
        let mut raw = RawScenario::default();
        Overrides { tc: Some(6.0), q_dot0: Some(0.25), ..Default::default() }.apply(&mut raw);
        assert_eq!((raw.controller.tc_s, raw.initial.q_dot_rad_s), (6.0, 0.25));
        assert!(help("q_dot0").ends_with("[file: initial.q_dot_rad_s]"), "{}", help("q_dot0"));
    }
}
