//! `arm view`: a live Foxglove connection to a running stack, off the control loop.
//!
//! - [`live`]: the statistics topic, computed from the samples the viewer read (a pure
//!   value, fed samples);
//! - [`serve`]: the process: joins the stack's domain as an outside reader (node
//!   `viewer`, which no start-up wait counts), reads the services with the realtime
//!   clock's safe overflow (a slow viewer loses samples, never slows a writer), and serves
//!   the Foxglove WebSocket protocol with the topics and field names of `run.mcap`, as JSON;
//! - [`door`]: the listener in front of the SDK's server, which takes the protocol's own
//!   subprotocol name (`foxglove.websocket.v1`) as well as the SDK's.

pub mod door;
pub mod live;
pub mod serve;
