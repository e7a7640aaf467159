//! A sample as a JSON message, and its JSON Schema: how `run.mcap` and the live Foxglove server
//! carry every sample, so that one Foxglove layout reads both. A message's fields are the
//! sample's fields in order, from its schema's field table ([`crate::wire::schema`]), without
//! padding; arrays are split into named fields (`e1`, `e2`, `e3`; the tracked weights under the
//! names of `weights.csv`). Non-finite numbers (NaN for the nominal controller's estimator
//! fields) are JSON `null`. Every ns stamp is written twice: as the integer `stamp_ns` (exact
//! for Rust, Python, C++) and as `stamp: {sec, nsec}`, Foxglove's time type, exact in JavaScript
//! too (a JSON number past 2^53 loses its last digits there).

use serde::ser::{Serialize, SerializeMap, Serializer};

use crate::wire::schema::{FieldRole, Logged};

/// What a message field holds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    Count(u64),
    Number(f64),
    Text(&'static str),
    /// A CLOCK_MONOTONIC (or simulated) instant in ns, written as Foxglove's time type
    /// `{"sec": u32-range integer, "nsec": 0..1e9}`: both parts stay below 2^53, so JavaScript
    /// tools read it exactly (a bare ns count past 2^53 ≈ 104 days of uptime would be rounded).
    Time(u64),
}

/// Splits a ns instant into Foxglove's `{sec, nsec}`.
pub fn sec_nsec(ns: u64) -> (u64, u64) {
    (ns / 1_000_000_000, ns % 1_000_000_000)
}

/// A sample's message: its fields in the order of the struct, as its schema's roles show them
/// (padding left out, arrays split into their named elements, stamps also as times).
pub fn message<S: Logged>(sample: &S) -> Vec<(&'static str, Value)> {
    let mut message = Vec::new();
    for field in S::SCHEMA.fields {
        let integer = || field.integer(sample).unwrap_or_default();
        match field.role {
            FieldRole::Count => message.push((field.name, Value::Count(integer()))),
            FieldRole::Stamp => {
                let time_name = field.name.strip_suffix("_ns").unwrap_or(field.name);
                message.push((field.name, Value::Count(integer())));
                message.push((time_name, Value::Time(integer())));
            }
            FieldRole::Number => message.extend(
                (field.numbers(sample).into_iter()).map(|x| (field.name, Value::Number(x))),
            ),
            FieldRole::Numbers(names) => message.extend(
                (names.iter().zip(field.numbers(sample)))
                    .map(|(name, x)| (*name, Value::Number(x))),
            ),
            FieldRole::Named(name_field, name_of) => {
                let code = integer();
                message.push((field.name, Value::Count(code)));
                let name = u32::try_from(code).map_or("unknown", name_of);
                message.push((name_field, Value::Text(name)));
            }
            FieldRole::Padding => {}
        }
    }
    message
}

/// The JSON Schema of `S`'s messages, from the fields of a default sample.
pub fn schema<S: Logged>() -> serde_json::Value {
    let fields = message(&S::default());
    let properties: serde_json::Map<String, serde_json::Value> = fields
        .iter()
        .map(|(name, value)| {
            let kind = match value {
                Value::Count(_) => serde_json::json!({ "type": "integer", "minimum": 0 }),
                // Not ["number", "null"]: Foxglove's schema parser takes one type per field.
                Value::Number(_) => serde_json::json!({
                    "type": "number",
                    "description": "null when not a finite number (NaN)"
                }),
                Value::Text(_) => serde_json::json!({ "type": "string" }),
                Value::Time(_) => serde_json::json!({
                    "type": "object",
                    "title": "time",
                    "description": "the ns stamp as Foxglove's time: sec * 1e9 + nsec, exact in JavaScript",
                    "properties": {
                        "sec": { "type": "integer", "minimum": 0 },
                        "nsec": { "type": "integer", "minimum": 0, "maximum": 999_999_999 },
                    },
                    "required": ["sec", "nsec"],
                }),
            };
            (name.to_string(), kind)
        })
        .collect();
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": S::SCHEMA.type_name,
        "description": S::DESCRIPTION,
        "type": "object",
        "properties": properties,
        "required": fields.iter().map(|(name, _)| name).collect::<Vec<_>>(),
    })
}

/// A message body: the fields as one JSON object, in order (non-finite numbers as null).
pub struct Message<'a>(&'a [(&'static str, Value)]);

impl Serialize for Message<'_> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(Some(self.0.len()))?;
        for (name, value) in self.0 {
            match value {
                Value::Count(n) => map.serialize_entry(name, n)?,
                Value::Number(x) => map.serialize_entry(name, x)?,
                Value::Text(s) => map.serialize_entry(name, s)?,
                Value::Time(ns) => {
                    let (sec, nsec) = sec_nsec(*ns);
                    map.serialize_entry(name, &serde_json::json!({ "sec": sec, "nsec": nsec }))?
                }
            }
        }
        map.end()
    }
}

/// Writes `sample`'s message into `body` (cleared first).
pub fn write_message<S: Logged>(sample: &S, body: &mut Vec<u8>) -> serde_json::Result<()> {
    body.clear();
    serde_json::to_writer(body, &Message(&message(sample)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::samples::{Pose, RunPhase, RunState, Status};

    #[test]
    fn schemas_name_every_field_with_its_json_type() {
        let status = schema::<Status>();
        assert_eq!(status["title"], "neuroadaptive.Status.v2");
        assert_eq!(status["properties"]["e1"]["type"], "number");
        assert_eq!(status["properties"]["tick"]["type"], "integer");
        let required = status["required"].as_array().expect("a list");
        assert_eq!(required.len(), message(&Status::default()).len());
        assert_eq!(
            schema::<RunState>()["properties"]["state_name"]["type"],
            "string"
        );
    }

    #[test]
    fn status_messages_name_the_tracked_weights_as_weights_csv_does() {
        let names: Vec<&str> = message(&Status::default())
            .iter()
            .map(|(n, _)| *n)
            .collect();
        let columns = crate::run::run_folder::WEIGHTS_HEADER.split(',').skip(1);
        for column in columns {
            assert!(names.contains(&column), "{column} in {names:?}");
        }
        let run_state = message(&RunState {
            state: RunPhase::Diverged.code(),
            ..RunState::default()
        });
        assert_eq!(
            &run_state[run_state.len() - 2..],
            [
                ("state", Value::Count(3)),
                ("state_name", Value::Text("diverged"))
            ]
        );
        assert_eq!(
            message(&Pose::default()).len(),
            9,
            "8 fields, the stamp twice, no padding"
        );
    }

    #[test]
    fn messages_keep_field_order_and_write_non_finite_numbers_as_null() {
        let fields = [
            ("tick", Value::Count(3)),
            ("x", Value::Number(0.1)),
            ("p", Value::Number(f64::NAN)),
            ("s", Value::Text("finished")),
            ("t", Value::Time((1 << 53) + 1)),
        ];
        let text = serde_json::to_string(&Message(&fields)).expect("serialises");
        assert_eq!(
            text,
            r#"{"tick":3,"x":0.1,"p":null,"s":"finished","t":{"sec":9007199,"nsec":254740993}}"#
        );
    }
}
