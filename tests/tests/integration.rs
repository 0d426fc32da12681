//! Real stacks end to end: four processes over iceoryx2 in a domain of their own each.

// stepped clock: the stack equals the in-process reference bit for bit
mod stepped;
// realtime clock: traffic counts, no loss, tracking as in the reference
mod realtime;
// the launcher, plants that break the contract, outside readers
mod lifecycle;
// what any plant must do (runs against ARM_PLANT_CMD when set)
mod conformance;
// stalls, bad values and duplicates end at the safe action or are counted
mod faults;
// the Dynamixel backend over the emulated servo, through a pseudo-terminal
mod dynamixel;
// the records through independent readers
mod records;
// the loop split across two hosts over Zenoh (network namespaces), and a remote monitor
mod network;
// live trajectories: posts to a running stack, answered by rule, recorded and replayed
mod live;
// record and replay: the records re-run through the law and the gate, bit for bit
mod replays;
// the live view: a Foxglove WebSocket client reads the run as it runs
mod live_view;
// `arm top` under tmux: a running stack's figures read off the screen
mod arm_top;
// several joints on one bus: a chain of stacks and its bus host
mod bus;
// SIGHUP (a closed terminal): the same safe stop as Ctrl-C
mod hangup;
// a disk that fills mid-run: the records stop, the run and its report do not
mod disk;
// the pages' commands run as written
mod docs;
// a driver with a device table of its own, added without touching the contract
mod drivers;
