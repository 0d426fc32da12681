//! The closing counts of the programs beside the loop, each written as JSON where the
//! program is told (the emulated servo's `--end-json`, the bus host's `--report`, the
//! bridge's `--counts-json`) and read here by one helper, [`read_json`]. Their prose lines
//! on stderr are for people; no test parses them.

use std::path::Path;

use crate::*;

/// The JSON file at `path` that `what` wrote, parsed; an error naming both and the text.
pub fn read_json<T: serde::de::DeserializeOwned>(what: &str, path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{what} {}: {e}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{what} {}: {e}\n{text}", path.display()))
}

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
        read_json("the emulator's --end-json", path)
    }

    /// Servo `id`'s end; an error naming the ids there are.
    pub fn servo(&self, id: u8) -> Result<&ServoEnd> {
        self.servos.iter().find(|s| s.id == id).ok_or_else(|| {
            format!("no servo {id} in the emulator's end (ids {:?})", self.servos.iter().map(|s| s.id).collect::<Vec<_>>())
        })
    }
}

/// What the bus host wrote to `--report FILE` when it stopped: its own report type.
pub type BusEnd = dynamixel::bus::BusReport;

/// A chain's bus report: `bus.json` in the directory `arm run --out` was given.
pub fn bus_end(out: &Path) -> Result<BusEnd> {
    read_json("the bus host's --report", &out.join(monitor::records::BUS_JSON))
}

/// What a bridge wrote to `--counts-json FILE` when it stopped: its link traffic per
/// channel. `arm run` puts it at `bridge.json` in the run's `--out`.
pub fn bridge_end(out: &Path) -> Result<protocol::messages::BridgeTraffic> {
    read_json("the bridge's --counts-json", &out.join(monitor::records::BRIDGE_JSON))
}
