//! The reference's node: the figure-of-eight (eq 37) sampled tick by tick, published ahead of
//! the poses so that the controller has sample k when pose k arrives.

use crate::config::{ReferenceConfig, Scenario};
use crate::paper::reference::ReferenceGenerator;
use crate::wire::samples;

/// The reference samples in tick order, skipping ahead when the poses are far ahead of it.
#[derive(Debug, Clone)]
pub struct ReferenceNode {
    shape: ReferenceConfig,
    period: f64,
    generator: ReferenceGenerator,
}

impl ReferenceNode {
    pub fn new(scenario: &Scenario) -> Self {
        let period = scenario.timing.period_s;
        ReferenceNode {
            shape: scenario.reference.clone(),
            period,
            generator: ReferenceGenerator::new(&scenario.reference, period),
        }
    }

    /// The tick of the next sample.
    pub fn next_tick(&self) -> u64 {
        self.generator.next_tick()
    }

    /// The next sample, stamped `stamp_ns`.
    pub fn next(&mut self, stamp_ns: u64) -> samples::Reference {
        samples::Reference::from_sample(&self.generator.next_sample(), stamp_ns)
    }

    /// The samples up to tick `through`, in order. When the node is more than `lead` + 1 ticks
    /// behind (it joined a running set), it skips ahead to `through − lead` instead of replaying
    /// every old sample.
    pub fn through(&mut self, through: u64, lead: u64, stamp_ns: u64) -> Vec<samples::Reference> {
        if self.generator.next_tick() + lead + 1 < through {
            self.generator = ReferenceGenerator::starting_at(
                &self.shape,
                self.period,
                through.saturating_sub(lead),
            );
        }
        let count = (through + 1).saturating_sub(self.generator.next_tick());
        (0..count).map(|_| self.next(stamp_ns)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_come_in_tick_order_up_to_the_asked_tick() {
        let mut node = ReferenceNode::new(&crate::node::paper_scenario());
        let ticks: Vec<u64> = node.through(1, 2, 7).iter().map(|r| r.tick).collect();
        assert_eq!(ticks, [0, 1]);
        assert!(node.through(1, 2, 8).is_empty(), "nothing twice");
        let next: Vec<u64> = node.through(3, 2, 9).iter().map(|r| r.tick).collect();
        assert_eq!(next, [2, 3]);
        assert_eq!(node.next(10).stamp_ns, 10);
    }

    #[test]
    fn a_node_far_behind_skips_to_the_lead_before_the_asked_tick() {
        let scenario = crate::node::paper_scenario();
        let mut node = ReferenceNode::new(&scenario);
        let samples = node.through(500, 2, 1);
        let ticks: Vec<u64> = samples.iter().map(|r| r.tick).collect();
        assert_eq!(ticks, [498, 499, 500]);
        // The skipped-to samples are the reference's own, not a restart of the curve.
        let mut fresh = ReferenceGenerator::new(&scenario.reference, scenario.timing.period_s);
        let expected = (0..=500).map(|_| fresh.next_sample()).last().unwrap();
        assert_eq!(samples[2].sample(), expected);
    }
}
