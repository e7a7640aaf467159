//! The processes of a run's set by role. A role's name is the one it has everywhere: its program,
//! its iceoryx2 node, its `[supervision.<role>]` and `[realtime.<role>]` sections, `summary.json`
//! and the supervisor's messages.

use std::fmt;

/// One process of the set the supervisor starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Role {
    /// Serves the run to remote monitors (`supervisor --remote`).
    Bridge,
    Logger,
    Controller,
    /// A second controller whose command the plant applies when the controller's is late.
    Standby,
    Reference,
    /// Simulates the robot; its exit ends the run.
    Plant,
}

impl Role {
    pub const ALL: [Role; 6] = [
        Role::Bridge,
        Role::Logger,
        Role::Controller,
        Role::Standby,
        Role::Reference,
        Role::Plant,
    ];

    /// The role's name in files and messages.
    pub const fn as_str(self) -> &'static str {
        match self {
            Role::Bridge => "bridge",
            Role::Logger => "logger",
            Role::Controller => "controller",
            Role::Standby => "standby",
            Role::Reference => "reference",
            Role::Plant => "plant",
        }
    }
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_role_has_its_own_name() {
        let names: Vec<&str> = Role::ALL.iter().map(|r| r.as_str()).collect();
        assert_eq!(
            names,
            [
                "bridge",
                "logger",
                "controller",
                "standby",
                "reference",
                "plant"
            ]
        );
        assert_eq!(Role::Controller.to_string(), "controller");
    }
}
