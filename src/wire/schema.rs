//! Each sample's schema, written once: [`wire_samples!`] declares the `#[repr(C)]` structs of
//! [`super::samples`] together with their field tables (name, type, offset, unit, how a log shows
//! it). Everything else that names a sample's fields is derived from these tables — the services'
//! `layout` attribute, the MCAP channels and their JSON schemas, the Zenoh keys — or checked
//! against them by tests: docs/protocol.md's payload tables and the Python ctypes mirror
//! (tests/protocol_doc.rs).

use bytemuck::Pod;
use iceoryx2::prelude::ZeroCopySend;

/// The type of a field on the wire (native byte order).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldType {
    U32,
    U64,
    F64,
    /// `[f64; N]`.
    F64s(usize),
}

impl FieldType {
    /// Bytes of the field.
    pub const fn size(self) -> usize {
        match self {
            FieldType::U32 => 4,
            FieldType::U64 | FieldType::F64 => 8,
            FieldType::F64s(n) => 8 * n,
        }
    }
}

/// As docs/protocol.md and the `layout` attribute write it: `u64`, `[f64; 3]`.
impl std::fmt::Display for FieldType {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FieldType::U32 => f.write_str("u32"),
            FieldType::U64 => f.write_str("u64"),
            FieldType::F64 => f.write_str("f64"),
            FieldType::F64s(n) => write!(f, "[f64; {n}]"),
        }
    }
}

/// A Rust type a sample field may have.
pub trait WireValue {
    const TYPE: FieldType;
}

impl WireValue for u32 {
    const TYPE: FieldType = FieldType::U32;
}

impl WireValue for u64 {
    const TYPE: FieldType = FieldType::U64;
}

impl WireValue for f64 {
    const TYPE: FieldType = FieldType::F64;
}

impl<const N: usize> WireValue for [f64; N] {
    const TYPE: FieldType = FieldType::F64s(N);
}

/// What a field means to a reader of the log (`run.mcap`): which message fields it becomes.
#[derive(Debug, Clone, Copy)]
pub enum FieldRole {
    /// An integer (`u32`, `u64`): one integer field.
    Count,
    /// A ns instant `<name>_ns` (`u64`): the integer, then `<name>` as a time `{sec, nsec}`.
    Stamp,
    /// An `f64`: one number field.
    Number,
    /// An `[f64; N]`: one number field per element, under these N names.
    Numbers(&'static [&'static str]),
    /// A `u32` code: the integer, then its name under this field name.
    Named(&'static str, fn(u32) -> &'static str),
    /// Explicit padding (0): not in the log.
    Padding,
}

/// One field of a sample's layout.
#[derive(Debug, Clone, Copy)]
pub struct Field {
    pub name: &'static str,
    pub ty: FieldType,
    /// Bytes from the start of the sample.
    pub offset: usize,
    /// Unit or note the `layout` attribute adds after the type (`[m]`, `(so far)`), or "".
    pub unit: &'static str,
    pub role: FieldRole,
}

impl Field {
    /// The field of `sample` as an integer; None for a float field.
    pub fn integer<S: Pod>(&self, sample: &S) -> Option<u64> {
        let bytes = &bytemuck::bytes_of(sample)[self.offset..self.offset + self.ty.size()];
        match self.ty {
            FieldType::U32 => Some(u32::from_ne_bytes(bytes.try_into().ok()?).into()),
            FieldType::U64 => Some(u64::from_ne_bytes(bytes.try_into().ok()?)),
            FieldType::F64 | FieldType::F64s(_) => None,
        }
    }

    /// The float elements of the field in `sample` (one for an `f64`); none for an integer field.
    pub fn numbers<S: Pod>(&self, sample: &S) -> Vec<f64> {
        let bytes = &bytemuck::bytes_of(sample)[self.offset..self.offset + self.ty.size()];
        match self.ty {
            FieldType::F64 | FieldType::F64s(_) => bytes
                .chunks_exact(8)
                .map(|b| f64::from_ne_bytes(b.try_into().expect("chunks of 8 bytes")))
                .collect(),
            FieldType::U32 | FieldType::U64 => Vec::new(),
        }
    }

    /// `name type[ unit]`, as in the `layout` attribute.
    fn layout(&self) -> String {
        if self.unit.is_empty() {
            format!("{} {}", self.name, self.ty)
        } else {
            format!("{} {} {}", self.name, self.ty, self.unit)
        }
    }
}

/// A sample's schema: its type name, topic, size and fields in memory order.
#[derive(Debug, Clone, Copy)]
pub struct Schema {
    /// The iceoryx2 type name with its layout version, e.g. `neuroadaptive.Pose.v1`: also the
    /// schema of its MCAP channel and of its Zenoh key.
    pub type_name: &'static str,
    /// `pose`: the last chunk of its service name and Zenoh key.
    pub topic: &'static str,
    /// The iceoryx2 service, `neuroadaptive/<topic>`.
    pub service: &'static str,
    pub size: usize,
    pub fields: &'static [Field],
}

impl Schema {
    /// The fields in memory order with types and units, as the services' `layout` attribute
    /// gives them: `tick u64; stamp_ns u64 (...); x f64 [m]; ...`.
    pub fn layout(&self) -> String {
        let full = self
            .fields
            .iter()
            .map(Field::layout)
            .collect::<Vec<_>>()
            .join("; ");
        if full.len() <= iceoryx2::constants::MAX_ATTRIBUTE_VALUE_LENGTH {
            return full;
        }
        // Too long for a service attribute: the fields and types alone.
        self.fields
            .iter()
            .map(|field| format!("{} {}", field.name, field.ty))
            .collect::<Vec<_>>()
            .join("; ")
    }
}

/// A sample of the wire, with its schema (implemented by [`wire_samples!`]).
pub trait WireSample: Pod + ZeroCopySend + Default {
    const SCHEMA: Schema;
    /// The CLOCK_MONOTONIC (or simulated) ns stamp every sample carries.
    fn stamp_ns(&self) -> u64;
}

/// A sample that has a channel in the run's log (`run.mcap`).
pub trait Logged: WireSample {
    /// `/<topic>`.
    const CHANNEL: &'static str;
    /// What the sample is, with units (the description of the channel's JSON schema).
    const DESCRIPTION: &'static str;
}

/// Declares the samples: each `#[repr(C)]` struct with its [`WireSample`] schema (and
/// [`Logged`] when it has `#[logged(DESCRIPTION)]`), and `SCHEMAS`, every schema in order.
///
/// A field is `pub NAME: TYPE as ROLE "UNIT"`: its [`FieldRole`] in the log and the unit or note of
/// the `layout` attribute ("" for none).
macro_rules! wire_samples {
    ($(
        $(#[doc = $doc:literal])*
        #[type_name($type_name:literal)]
        #[topic($topic:literal)]
        $(#[logged($description:literal)])?
        pub struct $name:ident {
            $(
                $(#[doc = $field_doc:literal])*
                pub $field:ident : $field_type:ty as $role:ident $(($($role_arg:expr),*))? $unit:literal
            ),* $(,)?
        }
    )*) => {
        $(
            $(#[doc = $doc])*
            #[derive(
                Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, bytemuck::Pod,
                bytemuck::Zeroable,
            )]
            #[type_name($type_name)]
            #[repr(C)]
            pub struct $name {
                $(
                    $(#[doc = $field_doc])*
                    pub $field: $field_type,
                )*
            }

            impl $crate::wire::schema::WireSample for $name {
                const SCHEMA: $crate::wire::schema::Schema = $crate::wire::schema::Schema {
                    type_name: $type_name,
                    topic: $topic,
                    service: concat!("neuroadaptive/", $topic),
                    size: std::mem::size_of::<$name>(),
                    fields: &[$(
                        $crate::wire::schema::Field {
                            name: stringify!($field),
                            ty: <$field_type as $crate::wire::schema::WireValue>::TYPE,
                            offset: std::mem::offset_of!($name, $field),
                            unit: $unit,
                            role: $crate::wire::schema::FieldRole::$role $(($($role_arg),*))?,
                        },
                    )*],
                };

                fn stamp_ns(&self) -> u64 {
                    self.stamp_ns
                }
            }

            $(
                impl $crate::wire::schema::Logged for $name {
                    const CHANNEL: &'static str = concat!("/", $topic);
                    const DESCRIPTION: &'static str = $description;
                }
            )?
        )*

        /// The schema of every sample, in the order of docs/protocol.md.
        pub const SCHEMAS: &[&$crate::wire::schema::Schema] = &[
            $(&<$name as $crate::wire::schema::WireSample>::SCHEMA),*
        ];
    };
}

pub(crate) use wire_samples;
