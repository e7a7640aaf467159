//! The processes of a run's set by role. A role's name is the one it has everywhere: its program,
//! its iceoryx2 node, its `[supervision.<role>]` and `[realtime.<role>]` sections, `summary.json`
//! and the supervisor's messages. One role runs another program: the mirror is a `monitor`
//! ([`Role::program`]), whose node is a monitor's and which takes no real-time profile.

use std::fmt;

/// One process of the set the supervisor starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Role {
    /// Serves the run to remote monitors (`supervisor --remote`).
    Bridge,
    /// Mirrors the run into ROS 2 (`supervisor --ros2`): `monitor --ros2`.
    Mirror,
    Logger,
    Controller,
    /// A second controller whose command the plant applies when the controller's is late.
    Standby,
    Reference,
    /// Simulates the robot; its exit ends the run.
    Plant,
}

impl Role {
    pub const ALL: [Role; 7] = [
        Role::Bridge,
        Role::Mirror,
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
            Role::Mirror => "mirror",
            Role::Logger => "logger",
            Role::Controller => "controller",
            Role::Standby => "standby",
            Role::Reference => "reference",
            Role::Plant => "plant",
        }
    }
}

impl Role {
    /// The program that fills the role: the role's own name, but the standby's (the controller)
    /// and the mirror's (the monitor).
    pub const fn program(self) -> &'static str {
        match self {
            Role::Standby => Role::Controller.as_str(),
            Role::Mirror => "monitor",
            role => role.as_str(),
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
                "mirror",
                "logger",
                "controller",
                "standby",
                "reference",
                "plant"
            ]
        );
        assert_eq!(Role::Controller.to_string(), "controller");
        assert_eq!(Role::Mirror.program(), "monitor");
        assert_eq!(Role::Standby.program(), "controller");
    }
}
