//! docs/protocol.md is the published contract of the controller slot, and
//! examples/python/neuroadaptive_wire.py its Python mirror: both must be the samples' schemas
//! (src/wire/samples.rs), field by field, so that neither can drift from the code.

mod common;

use std::process::Command;

use common::protocol::{DocumentedPayload, documented_payloads};
use common::{repo_file, run, text};
use neuroadaptive::process::bus;
use neuroadaptive::process::remote::keys::RemoteTopic;
use neuroadaptive::wire::samples::SCHEMAS;
use neuroadaptive::wire::schema::Schema;

/// (offset, name, type) of every field of a schema, as the page writes them.
fn fields(schema: &Schema) -> Vec<(usize, String, String)> {
    schema
        .fields
        .iter()
        .map(|f| (f.offset, f.name.to_string(), f.ty.to_string()))
        .collect()
}

#[test]
fn the_documented_payloads_are_the_rust_layouts() {
    let documented = documented_payloads();
    assert_eq!(
        documented
            .iter()
            .map(|p| p.type_name.as_str())
            .collect::<Vec<_>>(),
        SCHEMAS.iter().map(|s| s.type_name).collect::<Vec<_>>(),
        "docs/protocol.md documents every payload, in this order"
    );
    for (doc, schema) in documented.iter().zip(SCHEMAS) {
        assert_eq!(doc.size, schema.size, "{}: size", schema.type_name);
        assert_eq!(
            doc.fields,
            fields(schema),
            "{}: the offset table",
            schema.type_name
        );
    }
}

#[test]
fn the_documented_zenoh_keys_are_the_remote_topics() {
    let page = std::fs::read_to_string(repo_file("docs/protocol.md")).unwrap();
    let documented: Vec<Vec<&str>> = page
        .lines()
        .filter_map(|line| line.strip_prefix("| `neuroadaptive/<run>/"))
        .map(|row| {
            row.split(" | ")
                .map(|cell| cell.trim_matches('`'))
                .collect()
        })
        .collect();
    let remote: Vec<Vec<String>> = RemoteTopic::ALL
        .iter()
        .map(|t| {
            vec![
                t.suffix().to_string(),
                t.type_name().to_string(),
                t.size().to_string(),
            ]
        })
        .collect();
    assert_eq!(
        documented.iter().map(|row| &row[..3]).collect::<Vec<_>>(),
        remote.iter().map(|row| &row[..]).collect::<Vec<_>>(),
        "docs/protocol.md, Reading a run over Zenoh: key, type name, bytes"
    );
}

/// The structures of the Python mirror, by topic: service name, type name, size, fields.
/// Loaded with a bare `python3`: the structures need only ctypes, so the iceoryx2 module the
/// mirror imports (for its functions) is stubbed.
fn python_payloads() -> serde_json::Value {
    let script = "import json, sys, types\n\
        sys.modules['iceoryx2'] = types.ModuleType('iceoryx2')\n\
        import neuroadaptive_wire as w\n\
        print(json.dumps({topic: dict(service=name, **w.layout(payload))\n\
            for topic, (name, payload, _) in w.TOPICS.items()}))";
    let out = run(Command::new("python3")
        .current_dir(repo_file("examples/python"))
        .args(["-c", script]));
    assert!(out.status.success(), "{}", text(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("the script prints JSON")
}

#[test]
fn the_python_structures_are_the_rust_layouts() {
    let python = python_payloads();
    let topics = python.as_object().expect("topic -> payload");
    assert_eq!(
        topics.keys().collect::<Vec<_>>(),
        [
            "pose",
            "reference",
            "reference_ahead",
            "command",
            "standby_command",
            "status",
            "run_state"
        ],
        "the topics the mirror opens"
    );
    for (topic, payload) in topics {
        // A standby's commands are Command samples under the standby's service name, the
        // references ahead Reference samples under theirs.
        let (sample, service) = match topic.as_str() {
            "standby_command" => ("command", bus::STANDBY_COMMAND.name),
            "reference_ahead" => ("reference", bus::REFERENCE_AHEAD.name),
            other => (other, ""),
        };
        let schema = SCHEMAS
            .iter()
            .find(|s| s.topic == sample)
            .unwrap_or_else(|| panic!("{topic}: no such sample in src/wire/samples.rs"));
        let name = schema.type_name;
        let service = if service.is_empty() {
            schema.service
        } else {
            service
        };
        assert_eq!(payload["service"], service, "{name}: service name");
        assert_eq!(payload["type_name"], name, "{topic}: type name");
        assert_eq!(payload["size"], schema.size, "{name}: size");
        let python_fields: Vec<(usize, String, String)> =
            serde_json::from_value(payload["fields"].clone()).expect("[offset, name, type] rows");
        assert_eq!(python_fields, fields(schema), "{name}: fields");
    }
}

#[test]
fn every_type_name_carries_its_layout_version() {
    for DocumentedPayload { type_name, .. } in documented_payloads() {
        let version = type_name.rsplit_once(".v").map(|(_, v)| v);
        assert!(
            type_name.starts_with("neuroadaptive.")
                && version.is_some_and(|v| v.parse::<u32>().is_ok_and(|n| n >= 1)),
            "{type_name}"
        );
    }
}
