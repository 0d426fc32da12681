//! A chain: several joints on one bus, each joint on its own domain with its own law,
//! rule and records, served by one controller, one gate and one monitor for all, and one
//! bus host.
//!
//! A chain file is a scenario with a `[[joints]]` list and an optional `[chain]` table.
//! Its sections (`[plant]`, `[controller]`, `[dynamixel]`, …) are what the joints share;
//! each joint lists its `id` (the servo's id on the bus), an optional `name`, and any
//! section of its own, merged over the shared one key by key:
//!
//! ```toml
//! [chain]
//! on_joint_fault = "stop_all"      # or "continue"
//!
//! [[joints]]
//! id = 1
//!
//! [[joints]]
//! id = 2
//! initial = { q_rad = 0.5 }
//! dynamixel = { zero_position_pulse = 2048 }
//! ```
//!
//! Every joint ticks with the bus, so none may set its own `[simulation]`, nor the bus's
//! `dynamixel.port` or `dynamixel.baud_rate`.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::config::{read_text, ConfigError, RawScenario, Scenario};

/// The key of the joint list.
pub const JOINTS: &str = "joints";
/// The key of the chain's own settings.
pub const CHAIN: &str = "chain";
/// The most joints one bus host serves.
pub const MAX_JOINTS: usize = 16;

/// What the other joints do when one joint faults (its limits, its servo's hardware
/// error, its lost controller): a robot's joints are coupled, so by default all stop.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OnJointFault {
    /// Every joint goes to its safe torque and its stack ends, naming the joint that faulted.
    #[default]
    StopAll,
    /// The other joints go on; the faulted one is left out of the bus's reads and writes.
    Continue,
}

impl std::fmt::Display for OnJointFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            OnJointFault::StopAll => "stop_all",
            OnJointFault::Continue => "continue",
        })
    }
}

/// The `[chain]` table.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ChainParams {
    pub on_joint_fault: OnJointFault,
}

/// One joint of a chain.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// The servo's id on the bus (`dynamixel.id` of its scenario).
    pub id: u8,
    /// What reports call it ("joint 2" unless named).
    pub name: String,
    /// The joint's own scenario: the shared sections with its own merged over them.
    pub scenario: Scenario,
    /// The same as a scenario file (what the joint's stack is started with).
    pub toml: String,
}

impl Joint {
    /// The joint's domain in a chain run on `base`: `BASE-jID`.
    pub fn domain(&self, base: &str) -> String {
        format!("{base}-j{}", self.id)
    }

    /// The joint's records directory in a chain's records directory: `joint-ID`.
    pub fn dir_name(&self) -> String {
        format!("joint-{}", self.id)
    }
}

/// A chain file, checked: every joint's scenario is valid on its own.
#[derive(Debug, Clone, PartialEq)]
pub struct Chain {
    pub params: ChainParams,
    pub joints: Vec<Joint>,
}

/// The sections a joint may set for itself.
const JOINT_SECTIONS: [&str; 10] =
    ["plant", "disturbance", "reference", "initial", "controller", "rbf", "trigger", "safety", "dynamixel", "device"];

fn bad(message: String) -> ConfigError {
    ConfigError::Table { table: JOINTS.into(), message }
}

impl Chain {
    /// The chain in `path`, or None when the file lists no `[[joints]]` (a one-joint
    /// scenario). `adjust` changes each joint's scenario before it is checked (the
    /// command line's overrides).
    pub fn from_file(path: &Path, adjust: &dyn Fn(&mut RawScenario)) -> Result<Option<Chain>, ConfigError> {
        let text = read_text(path)?;
        let table: toml::Table =
            toml::from_str(&text).map_err(|e| ConfigError::Parse { path: path.to_owned(), message: e.to_string() })?;
        if !table.contains_key(JOINTS) {
            return Ok(None);
        }
        Self::from_table(table, adjust).map(Some)
    }

    /// The chain a parsed file describes.
    pub fn from_table(mut table: toml::Table, adjust: &dyn Fn(&mut RawScenario)) -> Result<Chain, ConfigError> {
        let params: ChainParams = match table.remove(CHAIN) {
            Some(v) => crate::config::from_toml_value(v).map_err(|message| ConfigError::Table { table: CHAIN.into(), message })?,
            None => ChainParams::default(),
        };
        let Some(toml::Value::Array(list)) = table.remove(JOINTS) else {
            return Err(bad("must be a list of tables, [[joints]]".into()));
        };
        if list.is_empty() || list.len() > MAX_JOINTS {
            return Err(bad(format!("{} joints: a chain has 1 to {MAX_JOINTS}", list.len())));
        }
        let mut joints: Vec<Joint> = Vec::with_capacity(list.len());
        for (i, entry) in list.into_iter().enumerate() {
            let toml::Value::Table(own) = entry else {
                return Err(bad(format!("entry {i} is not a table")));
            };
            let joint = joint(&table, own, i, adjust)?;
            if joints.iter().any(|j| j.id == joint.id) {
                return Err(bad(format!("id {} is listed twice: each joint is one servo id on the bus", joint.id)));
            }
            joints.push(joint);
        }
        Ok(Chain { params, joints })
    }

    /// The joint with servo id `id`.
    pub fn joint(&self, id: u8) -> Option<&Joint> {
        self.joints.iter().find(|j| j.id == id)
    }

    /// Every joint's sample period and run length are the bus's.
    pub fn h_s(&self) -> f64 {
        self.joints.first().map_or(0.0, |j| j.scenario.h_s())
    }
}

/// Joint `i` of the list: `own` merged over the shared `base`.
fn joint(
    base: &toml::Table,
    mut own: toml::Table,
    i: usize,
    adjust: &dyn Fn(&mut RawScenario),
) -> Result<Joint, ConfigError> {
    let id = match own.remove("id") {
        Some(toml::Value::Integer(id)) if (0..=252).contains(&id) => id as u8,
        Some(v) => return Err(bad(format!("entry {i}: id = {v}: a servo id is an integer 0–252"))),
        None => return Err(bad(format!("entry {i}: no id (the servo's id on the bus)"))),
    };
    let name = match own.remove("name") {
        Some(toml::Value::String(s)) if !s.trim().is_empty() => s,
        Some(v) => return Err(bad(format!("id {id}: name = {v}: must be a non-empty string"))),
        None => format!("joint {id}"),
    };
    let mut merged = base.clone();
    for (section, value) in own {
        if !JOINT_SECTIONS.contains(&section.as_str()) {
            let why = if section == "simulation" {
                "every joint ticks with the bus: [simulation] is shared".to_owned()
            } else {
                format!("a joint may set {} (merged over the shared ones)", JOINT_SECTIONS.join(", "))
            };
            return Err(bad(format!("id {id}: `{section}`: {why}")));
        }
        let toml::Value::Table(keys) = value else {
            return Err(bad(format!("id {id}: `{section}` must be a table, e.g. {section} = {{ key = value }}")));
        };
        if section == "dynamixel" {
            if let Some(k) = keys.keys().find(|k| ["port", "baud_rate", "id"].contains(&k.as_str())) {
                return Err(bad(format!(
                    "id {id}: dynamixel.{k} belongs to the bus (or the joint's id), not one joint"
                )));
            }
        }
        let into = merged.entry(section).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        if let toml::Value::Table(t) = into {
            t.extend(keys);
        }
    }
    let base_name = merged.get("name").and_then(|v| v.as_str()).unwrap_or("chain").to_owned();
    merged.insert("name".into(), toml::Value::String(format!("{base_name}: {name}")));
    if let Some(toml::Value::Table(d)) = merged.get_mut("dynamixel") {
        d.insert("id".into(), toml::Value::Integer(i64::from(id)));
    }
    let mut raw = RawScenario::from_table(merged).map_err(|m| bad(format!("id {id}: {m}")))?;
    adjust(&mut raw);
    let text = toml::to_string(&raw).map_err(|e| bad(format!("id {id}: {e}")))?;
    let scenario = raw.validate().map_err(|e| bad(format!("id {id}: {e}")))?;
    Ok(Joint { id, name, scenario, toml: text })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chain(text: &str) -> Result<Chain, ConfigError> {
        Chain::from_table(toml::from_str(text).expect("test TOML parses"), &|_| {})
    }

    const BASE: &str = "name = \"two\"\n[initial]\nq_rad = 1.0\nq_dot_rad_s = 1.5\n[dynamixel]\nbaud_rate = 1000000\nzero_position_pulse = 0\n";

    #[test]
    fn a_joint_merges_its_tables_over_the_shared_ones_key_by_key() {
        let c = chain(&format!(
            "{BASE}[[joints]]\nid = 1\n[[joints]]\nid = 7\nname = \"wrist\"\ninitial = {{ q_rad = 0.5 }}\ndynamixel = {{ zero_position_pulse = 2048 }}\n"
        ))
        .expect("valid");
        assert_eq!(c.params.on_joint_fault, OnJointFault::StopAll, "all stop unless the chain says otherwise");
        let (a, b) = (&c.joints[0], &c.joints[1]);
        assert_eq!((a.id, a.name.as_str(), b.id, b.name.as_str()), (1, "joint 1", 7, "wrist"));
        assert_eq!(a.scenario.initial().q_rad, 1.0);
        assert_eq!(b.scenario.initial().q_rad, 0.5, "its own key");
        assert_eq!(b.scenario.initial().q_dot_rad_s, 1.5, "the shared key beside it");
        let d = b.scenario.dynamixel().expect("the shared [dynamixel]");
        assert_eq!(d.get("id").and_then(|v| v.as_integer()), Some(7), "its id is the servo's");
        assert_eq!(d.get("zero_position_pulse").and_then(|v| v.as_integer()), Some(2048));
        assert_eq!(d.get("baud_rate").and_then(|v| v.as_integer()), Some(1_000_000));
        assert_eq!(b.scenario.name(), "two: wrist");
        // The written scenario reads back as the same scenario.
        let back = RawScenario::from_toml(&b.toml).expect("parses").validate().expect("valid");
        assert_eq!(back, b.scenario);
    }

    #[test]
    fn what_belongs_to_the_bus_cannot_be_set_per_joint() {
        for (joint, words) in [
            ("id = 1\nsimulation = { sample_period_s = 0.002 }", "[simulation] is shared"),
            ("id = 1\ndynamixel = { baud_rate = 4000000 }", "dynamixel.baud_rate belongs to the bus"),
            ("id = 1\ncolour = { x = 1 }", "a joint may set"),
            ("id = 300", "an integer 0–252"),
            ("name = \"x\"", "no id"),
            ("id = 1\ninitial = { q_rad = 1e9 }", "id 1"),
        ] {
            let e = chain(&format!("{BASE}[[joints]]\n{joint}\n")).expect_err(joint).to_string();
            assert!(e.contains(words), "{joint}: {e}");
        }
        let e = chain(&format!("{BASE}[[joints]]\nid = 2\n[[joints]]\nid = 2\n")).expect_err("twice").to_string();
        assert!(e.contains("listed twice"), "{e}");
        let e =
            chain(&format!("{BASE}[chain]\non_joint_fault = \"ignore\"\n[[joints]]\nid = 2\n")).expect_err("policy");
        assert!(e.to_string().contains("chain"), "{e}");
    }

    #[test]
    fn a_chain_file_is_not_read_as_one_joints_scenario() {
        let e = RawScenario::from_toml(&format!("{BASE}[[joints]]\nid = 1\n")).expect_err("a chain");
        assert!(e.contains("chain of several joints"), "{e}");
        let c = chain(&format!("{BASE}[chain]\non_joint_fault = \"continue\"\n[[joints]]\nid = 3\n")).expect("valid");
        assert_eq!(c.params.on_joint_fault, OnJointFault::Continue);
    }
}
