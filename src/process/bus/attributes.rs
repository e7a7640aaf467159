//! What every service of a run says about itself: iceoryx2 attributes, stored in the service's
//! static config when the supervisor creates it and shown by `iox2 service details`, so that
//! someone who has never seen this project can tell what a service carries and which run it
//! belongs to. iceoryx2 allows 8 attributes per service, values of up to 256 bytes.

use iceoryx2::prelude::*;
use iceoryx2::service::attribute::{AttributeKey, AttributeValue};

use super::{BusError, bus_error};
use crate::config::value;
use crate::wire::schema::WireSample;

/// The run a service belongs to, as the supervisor starts it.
#[derive(Debug, Clone, PartialEq)]
pub struct RunDescription {
    pub run: String,
    /// The scenario file as given on the supervisor's command line.
    pub scenario: String,
    pub seed: u64,
    pub period_s: f64,
    pub lockstep: bool,
    /// `adaptive` or `nominal`.
    pub controller: &'static str,
}

/// What one service carries: what it is for, its payload type and the payload's fields.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceInfo {
    pub about: String,
    /// The payload's type name (with its layout version) and size.
    pub sample_type: String,
    /// The payload's fields in memory order, with types and units.
    pub layout: String,
}

/// The attribute keys, in the order `iox2 service details` lists them.
pub const KEYS: [&str; 8] = [
    "about",
    "sample_type",
    "layout",
    "run",
    "scenario",
    "seed",
    "period",
    "controller",
];

impl RunDescription {
    /// The attributes of a service carrying `info` in this run.
    pub fn attributes(&self, info: &ServiceInfo) -> Result<AttributeSpecifier, BusError> {
        let controller = match self.controller {
            "adaptive" => {
                "adaptive: two MLPs learn the robot's kinematics on line, tuned by an EKF (Bugeja & Fabri 2005)"
            }
            "nominal" => {
                "nominal: the same control law with the true nominal model, no learning (the baseline)"
            }
            other => other,
        };
        let period = if self.lockstep {
            format!(
                "{} s simulated per tick; lockstep: the loop runs as fast as it can",
                self.period_s
            )
        } else {
            format!("{} s per tick, real time", self.period_s)
        };
        let values = [
            info.about.clone(),
            info.sample_type.clone(),
            info.layout.clone(),
            format!(
                "{} (iceoryx2 prefix na_{}_; a run of the neuroadaptive unicycle controller)",
                self.run, self.run
            ),
            self.scenario.clone(),
            self.seed.to_string(),
            period,
            controller.to_string(),
        ];
        let mut specifier = AttributeSpecifier::new();
        for (key, value) in KEYS.iter().zip(values) {
            let attribute_key: AttributeKey = (*key)
                .try_into()
                .map_err(|e| bus_error(format!("attribute key {key}"), e))?;
            let attribute_value: AttributeValue = value
                .as_str()
                .try_into()
                .map_err(|e| bus_error(format!("attribute {key} = {value:?}"), e))?;
            specifier = specifier
                .define(&attribute_key, &attribute_value)
                .map_err(|e| bus_error(format!("attribute {key}"), e))?;
        }
        Ok(specifier)
    }
}

/// The tick period a service's `period` attribute gives ("0.01 s per tick, real time").
pub fn period_from_attribute(value: &str) -> Option<f64> {
    let (seconds, _) = value.split_once(" s ")?;
    parse_period(seconds)
}

/// A tick period written as a decimal number of seconds (> 0), as the run's services and its
/// bridge carry it.
pub fn parse_period(seconds: &str) -> Option<f64> {
    seconds.parse().ok().and_then(value::positive_finite)
}

impl ServiceInfo {
    /// A publish-subscribe service of payload `T`: its type and layout from `T`'s schema.
    pub fn samples<T: WireSample>(about: &str) -> Self {
        let schema = T::SCHEMA;
        ServiceInfo {
            about: about.to_string(),
            sample_type: format!(
                "{}: #[repr(C)] struct, {} bytes, native (x86-64: little-endian) byte order",
                schema.type_name, schema.size
            ),
            layout: schema.layout(),
        }
    }

    /// The checkpoint service: a slice of f64 (`payload`, what it holds) behind the user header
    /// `H`.
    pub fn checkpoints<H: WireSample>(about: &str, payload: &str) -> Self {
        let header = H::SCHEMA;
        ServiceInfo {
            about: about.to_string(),
            sample_type: format!(
                "[f64] slice with user header {} ({} bytes)",
                header.type_name, header.size
            ),
            layout: format!(
                "user header: {}. payload: [f64]: {payload}",
                header.layout()
            ),
        }
    }

    /// The event service that wakes the subscribers of the publish-subscribe service `name`.
    pub fn wake_up(name: &str) -> Self {
        ServiceInfo {
            about: format!(
                "wake-up for {name}: its publisher notifies after each sample, so subscribers sleep instead of polling"
            ),
            sample_type: "none: an event service (no payload)".to_string(),
            layout: format!("event id 0: a sample was published on {name}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::samples::{CheckpointHeader, Pose, SCHEMAS};

    #[test]
    fn every_layout_fits_in_an_attribute_value() {
        for schema in SCHEMAS {
            let layout = schema.layout();
            assert!(
                AttributeValue::try_from(layout.as_str()).is_ok(),
                "{}: {} bytes",
                schema.type_name,
                layout.len()
            );
        }
    }

    #[test]
    fn services_describe_their_payload_from_its_schema() {
        let pose = ServiceInfo::samples::<Pose>("poses");
        assert_eq!(
            pose.sample_type,
            "neuroadaptive.Pose.v1: #[repr(C)] struct, 64 bytes, native (x86-64: little-endian) byte order"
        );
        assert!(
            pose.layout
                .starts_with("tick u64; stamp_ns u64 (CLOCK_MONOTONIC ns at sending); x f64 [m];")
        );
        let checkpoint =
            ServiceInfo::checkpoints::<CheckpointHeader>("checkpoints", "the weights z");
        assert_eq!(
            checkpoint.sample_type,
            "[f64] slice with user header neuroadaptive.CheckpointHeader.v1 (32 bytes)"
        );
        assert_eq!(
            checkpoint.layout,
            "user header: tick u64; stamp_ns u64; v f64; w f64 (the command sent on that tick). payload: [f64]: the weights z"
        );
    }

    #[test]
    fn the_period_is_read_back_from_what_attributes_write() {
        assert_eq!(
            period_from_attribute("0.02 s per tick, real time"),
            Some(0.02)
        );
        assert_eq!(
            period_from_attribute(
                "0.001 s simulated per tick; lockstep: the loop runs as fast as it can"
            ),
            Some(0.001)
        );
        assert_eq!(period_from_attribute("fast"), None);
        assert_eq!(period_from_attribute("-1 s per tick"), None);
    }
}
