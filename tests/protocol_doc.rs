//! docs/protocol.md is the published contract of the controller slot: its payload tables must be
//! the layouts of src/wire/samples.rs, field by field, so that the page cannot drift from the code.

mod common;

use std::mem::{offset_of, size_of, size_of_val};

use common::protocol::{DocumentedPayload, documented_payloads};
use iceoryx2::prelude::ZeroCopySend;
use neuroadaptive::wire::samples::{
    Applied, CheckpointHeader, Command, LoggerProgress, Pose, Reference, RunState, Status,
};

/// (offset, name, type, size) of a field of a Rust payload.
type Field = (usize, &'static str, &'static str, usize);

/// The fields of `$ty` as (offset_of!, name, type, size); the type names are those of the page.
macro_rules! layout {
    ($ty:ident { $($field:ident : $doc_ty:literal),* $(,)? }) => {{
        let value = $ty::default();
        let fields: Vec<Field> = vec![
            $((offset_of!($ty, $field), stringify!($field), $doc_ty, size_of_val(&value.$field))),*
        ];
        // SAFETY: type_name only returns the name given to the derive.
        (unsafe { <$ty as ZeroCopySend>::type_name() }, size_of::<$ty>(), fields)
    }};
}

fn rust_payloads() -> Vec<(&'static str, usize, Vec<Field>)> {
    vec![
        layout!(Pose {
            tick: "u64",
            stamp_ns: "u64",
            x: "f64",
            y: "f64",
            theta: "f64",
            command_latency_ns: "u64",
            deadline_misses: "u64",
            flags: "u32",
            _pad: "u32"
        }),
        layout!(Reference {
            tick: "u64",
            stamp_ns: "u64",
            x: "f64",
            y: "f64",
            theta: "f64",
            v: "f64",
            w: "f64"
        }),
        layout!(Command {
            tick: "u64",
            stamp_ns: "u64",
            v: "f64",
            w: "f64",
            flags: "u32",
            _pad: "u32"
        }),
        layout!(Status {
            tick: "u64",
            stamp_ns: "u64",
            pose_stamp_ns: "u64",
            e: "[f64; 3]",
            v: "f64",
            w: "f64",
            p_mean_diag: "f64",
            weight_min: "f64",
            weight_max: "f64",
            tracked_weights: "[f64; 3]",
            compute_ns: "u64",
            deferred_ns: "u64",
            rejected_inputs: "u64",
            flags: "u32",
            _pad: "u32",
            t_hat_over_t: "[f64; 2]"
        }),
        layout!(Applied {
            tick: "u64",
            stamp_ns: "u64",
            v: "f64",
            w: "f64",
            flags: "u32",
            _pad: "u32"
        }),
        layout!(RunState {
            stamp_ns: "u64",
            last_tick: "u64",
            ticks_planned: "u64",
            deadline_misses: "u64",
            state: "u32",
            _pad: "u32"
        }),
        layout!(CheckpointHeader {
            tick: "u64",
            stamp_ns: "u64",
            v: "f64",
            w: "f64"
        }),
        layout!(LoggerProgress {
            tick: "u64",
            stamp_ns: "u64"
        }),
    ]
}

#[test]
fn the_documented_payloads_are_the_rust_layouts() {
    let documented = documented_payloads();
    let rust = rust_payloads();
    assert_eq!(
        documented
            .iter()
            .map(|p| p.type_name.as_str())
            .collect::<Vec<_>>(),
        rust.iter().map(|(name, _, _)| *name).collect::<Vec<_>>(),
        "docs/protocol.md documents every payload, in this order"
    );
    for (doc, (type_name, size, fields)) in documented.iter().zip(&rust) {
        assert_eq!(doc.size, *size, "{type_name}: size");
        let expected: Vec<(usize, String, String)> = fields
            .iter()
            .map(|(offset, name, ty, _)| (*offset, name.to_string(), ty.to_string()))
            .collect();
        assert_eq!(doc.fields, expected, "{type_name}: the offset table");
        // The listed fields tile the struct: no field of the struct is left out of the page.
        let mut end = 0;
        for (offset, name, _, field_size) in fields {
            assert_eq!(
                *offset, end,
                "{type_name}.{name}: a gap or an unlisted field before it"
            );
            end = offset + field_size;
        }
        assert_eq!(end, *size, "{type_name}: fields after the last listed one");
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
