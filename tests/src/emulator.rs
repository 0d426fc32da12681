//! The emulated servo's closing counts (its `--end-json` file), read by one helper.

use std::path::Path;

use crate::*;

/// What `dxl-emulator --end-json FILE` wrote when its driver exited: the driver's exit
/// status and how each servo was left, with its counts. The one reader of the emulator's
/// closing counts in the tests (its prose line is for people).
#[derive(Debug, serde::Deserialize)]
pub struct EmulatorEnd {
    pub driver_status: i32,
    pub servos: Vec<ServoEnd>,
}

/// One servo in [`EmulatorEnd`].
#[derive(Debug, serde::Deserialize)]
pub struct ServoEnd {
    pub id: u8,
    /// The torque still on and the watchdog not fired: the driver left it driving.
    pub torque_on: bool,
    pub watchdog_stopped: bool,
    pub counts: ServoCounts,
}

/// The emulator's counts of one servo that the tests read (`dynamixel::emulator::EmulatorCounts`).
#[derive(Debug, serde::Deserialize)]
pub struct ServoCounts {
    /// Sync Writes that carried this servo's Goal Current.
    pub sync_goal_writes: u64,
    pub watchdog_expiries: u64,
    /// The longest time the torque was on with no packet for this servo, µs.
    pub torque_on_silence_max_us: u64,
}

impl EmulatorEnd {
    /// The file at `path`, parsed.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("the emulator's --end-json {}: {e}", path.display()))?;
        serde_json::from_str(&text).map_err(|e| format!("the emulator's --end-json {}: {e}\n{text}", path.display()))
    }

    /// Servo `id`'s end; an error naming the ids there are.
    pub fn servo(&self, id: u8) -> Result<&ServoEnd> {
        self.servos.iter().find(|s| s.id == id).ok_or_else(|| {
            format!("no servo {id} in the emulator's end (ids {:?})", self.servos.iter().map(|s| s.id).collect::<Vec<_>>())
        })
    }
}

