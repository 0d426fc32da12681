//! The samples' channels of `run.mcap` in the ROS 1 message encoding: each message is a
//! [`Delivery`] followed by the sample's `#[repr(C)]` bytes, exactly as the monitor
//! received them, and a `ros1msg` schema names every field of those bytes. ROS 1 lays a
//! message out as its fields one after another, little-endian, with no padding and no
//! length for a fixed array; every sample is `#[repr(C)]` without implicit padding, so
//! the same bytes are both what a replay needs (every float exact, a NaN's payload too)
//! and a message Foxglove plots by name. One copy of each sample, no JSON beside it: at
//! 1 kHz the JSON copies were most of the records' CPU (docs/performance.md).
//!
//! [`decode`] reads such a message back by its schema, [`decode_message`] one of
//! `run.mcap` by its channel's schema, for tests and tools.

use protocol::law::LAW_SLOTS;
use protocol::messages::RECORDED_SWITCHES;

/// The message encoding of the samples' channels.
pub const ENCODING: &str = "ros1";
/// Their schemas' encoding.
pub const SCHEMA_ENCODING: &str = "ros1msg";

/// The fields of the [`Delivery`] before every sample.
const DELIVERY: &str = "\
# How the sample reached the monitor: when the drain that took it began (CLOCK_MONOTONIC ns),
# and from which writer of its service (1; 2 for a writer restarted once, and so on).
uint64 delivery_received_ns
uint64 delivery_writer
";

/// The schema name and `ros1msg` text of the three services' samples (state, command,
/// actuation), in that order: the delivery's fields, then the sample's in declaration
/// order (`protocol::messages`; units in the names).
pub fn schemas() -> [(&'static str, String); 3] {
    let s = RECORDED_SWITCHES;
    let state = format!(
        "{DELIVERY}\
uint64 seq
uint64 tick
float64 t_s
float64 q_rad
float64 q_dot_rad_s
float64 torque_applied_nm
uint64 publish_ns
uint64 actuations_received
# 18446744073709551615 (2^64 - 1) until the first actuation is applied
uint64 actuation_seq_applied
uint64 actuation_received_ns
uint64 actuation_answers_ns
uint64 lateness_ns
uint64 missed_deadlines
uint32 flags
# For replay: the torque's switches within the interval that ended at this sample
uint32 interval_switches
uint64[{s}] switch_offset_ns
float64 interval_torque_nm
float64[{s}] switch_torque_nm
"
    );
    let command = format!(
        "{DELIVERY}\
uint64 seq
uint64 tick
float64 t_s
float64 psi_nm
float64 z1_rad
# The law's diagnostics, named by its slot table (the paper's law: z2 rad/s, alpha1 rad/s, theta_hat)
float64[{LAW_SLOTS}] slots
float64 yd_rad
float64 yd_dot_rad_s
uint64 state_publish_ns
uint64 publish_ns
uint32 flags
uint32 reject_reason
"
    );
    let actuation = format!(
        "{DELIVERY}\
uint64 seq
uint64 tick
float64 t_s
float64 u_nm
uint64 event_index
uint64 state_publish_ns
uint64 publish_ns
uint32 flags
uint32 reserved
"
    );
    [("arm_msgs/PlantState", state), ("arm_msgs/ControllerCommand", command), ("arm_msgs/GateActuation", actuation)]
}

/// One field of a `ros1msg` schema: its name, primitive type and array length (1 for a
/// scalar).
struct Field<'a> {
    name: &'a str,
    kind: &'a str,
    len: usize,
}

/// The fields of a flat `ros1msg` schema (primitives and fixed arrays of them, as
/// [`schemas`] writes), or why it is not one.
fn fields(schema: &str) -> Result<Vec<Field<'_>>, String> {
    let mut out = Vec::new();
    for line in schema.lines() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let (ty, name) = line.split_once(' ').ok_or_else(|| format!("not a field: {line:?}"))?;
        let (kind, len) = match ty.split_once('[') {
            Some((kind, n)) => {
                let len = n.trim_end_matches(']').parse().map_err(|_| format!("not a fixed array: {line:?}"))?;
                (kind, len)
            }
            None => (ty, 1),
        };
        out.push(Field { name: name.trim(), kind, len });
    }
    Ok(out)
}

/// Bytes of one element of a primitive type.
fn width(kind: &str) -> Option<usize> {
    Some(match kind {
        "uint8" | "int8" | "bool" => 1,
        "uint32" | "int32" | "float32" => 4,
        "uint64" | "int64" | "float64" => 8,
        _ => return None,
    })
}

/// A message of a flat `ros1msg` schema as a JSON object, field by field (an array
/// field as a JSON array; a float that is not finite as null, as JSON has no NaN).
pub fn decode(schema: &str, data: &[u8]) -> Result<serde_json::Map<String, serde_json::Value>, String> {
    let mut out = serde_json::Map::new();
    let mut at = 0;
    for f in fields(schema)? {
        let w = width(f.kind).ok_or_else(|| format!("{}: type {} is not a primitive", f.name, f.kind))?;
        let mut values = Vec::with_capacity(f.len);
        for _ in 0..f.len {
            let b = data.get(at..at + w).ok_or_else(|| format!("{}: the message ends at byte {}", f.name, data.len()))?;
            let mut word = [0u8; 8];
            word[..w].copy_from_slice(b);
            let bits = u64::from_le_bytes(word);
            values.push(match f.kind {
                "float64" => serde_json::Value::from(f64::from_bits(bits)),
                "float32" => serde_json::Value::from(f32::from_bits(bits as u32)),
                "int8" => serde_json::Value::from(bits as u8 as i8),
                "int32" => serde_json::Value::from(bits as u32 as i32),
                "int64" => serde_json::Value::from(bits as i64),
                "bool" => serde_json::Value::from(bits != 0),
                _ => serde_json::Value::from(bits),
            });
            at += w;
        }
        let value = if f.len == 1 { values.pop().unwrap_or_default() } else { serde_json::Value::from(values) };
        out.insert(f.name.to_owned(), value);
    }
    if at != data.len() {
        return Err(format!("the schema's fields are {at} bytes, the message {}", data.len()));
    }
    Ok(out)
}

/// A message of one of `run.mcap`'s samples' channels, read by that channel's schema
/// ([`decode`]); an error for a channel of another encoding.
pub fn decode_message(m: &mcap::Message) -> Result<serde_json::Map<String, serde_json::Value>, String> {
    let topic = &m.channel.topic;
    let schema = m.channel.schema.as_ref().ok_or_else(|| format!("{topic}: no schema"))?;
    if m.channel.message_encoding != ENCODING || schema.encoding != SCHEMA_ENCODING {
        return Err(format!("{topic}: {} messages with a {} schema, not ROS 1", m.channel.message_encoding, schema.encoding));
    }
    let text = std::str::from_utf8(&schema.data).map_err(|e| format!("{topic}: the schema is not text: {e}"))?;
    decode(text, &m.data).map_err(|e| format!("{topic}: {e}"))
}

#[cfg(test)]
mod tests {
    use protocol::messages::{ControllerCommand, GateActuation, PlantState};

    use super::*;
    use crate::records::Delivery;

    /// A sample whose every 4-byte word is a different small number, so each field of
    /// it, read at any other offset or width, reads another value.
    fn patterned<T: bytemuck::Pod>() -> T {
        let words: Vec<u32> = (1..=(std::mem::size_of::<T>() / 4) as u32).collect();
        bytemuck::pod_read_unaligned(bytemuck::cast_slice(&words))
    }

    /// Each schema is the sample's layout: every field the JSON records had (serde's
    /// names and values) is in it with the same value, read at its offset and width, and
    /// its fields are the delivery's and the sample's bytes, no more.
    fn schema_is_layout<T: bytemuck::Pod + serde::Serialize>(schema: &str) {
        let d = Delivery { received_ns: 0x1234_5678_9abc, writer: 2 };
        let x: T = patterned();
        let mut data = bytemuck::bytes_of(&d).to_vec();
        data.extend_from_slice(bytemuck::bytes_of(&x));
        let got = decode(schema, &data).unwrap();
        assert_eq!(got["delivery_received_ns"], 0x1234_5678_9abc_u64);
        assert_eq!(got["delivery_writer"], 2);
        let serde_json::Value::Object(want) = serde_json::to_value(x).unwrap() else { panic!("not an object") };
        for (name, value) in &want {
            assert_eq!(got.get(name), Some(value), "{name}");
        }
        assert!(got.len() > want.len(), "the delivery and the replay's fields are there too");
    }

    #[test]
    fn every_schema_is_its_samples_layout() {
        let [(_, s), (_, c), (_, a)] = schemas();
        schema_is_layout::<PlantState>(&s);
        schema_is_layout::<ControllerCommand>(&c);
        schema_is_layout::<GateActuation>(&a);
    }

    #[test]
    fn a_message_of_another_length_is_refused() {
        let [(_, s), ..] = schemas();
        let data = vec![0u8; 16 + std::mem::size_of::<PlantState>()];
        assert!(decode(&s, &data).is_ok());
        assert!(decode(&s, &data[..data.len() - 1]).unwrap_err().contains("ends at byte"));
        let longer = [data.as_slice(), &[0]].concat();
        assert!(decode(&s, &longer).unwrap_err().contains(&format!("the message {}", longer.len())));
    }
}
