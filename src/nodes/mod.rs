//! The bus nodes' logic, without the bus: what each service does with each message, so that it
//! can be tested by feeding scripted messages and composed in one process.
//!
//! The services under `services/` are thin loops around these types. The same code runs in
//! [`one_process`] (`padstream run --offline`), which is why a streamed run equals the offline
//! one byte for byte (architecture.md, principle 2).
//!
//! - [`buffers`]: queues that give memory back after a long gap's peak.
//! - [`message_conversions`]: the library's records to and from the bus messages of
//!   `padstream-messages`.
//! - [`filter_node`]: validation, the star-watermark merge and the EKF of the filter node.
//! - [`definitive`]: the filter node's windowed smoother, the definitive product's rows.
//! - [`filter_intake`]: a filter's stream checked by the product node (a plug-in is untrusted):
//!   rejects counted by reason, epochs it did not deliver kept as flagged rows.
//! - [`filter_stream`]: one filter's stream in the product node: checked, labelled, summarised,
//!   written to its quicklook files.
//! - [`quicklook`]: the filter's rows as the quicklook writes them, starless ones flagged.
//! - [`gap_detector`]: starless intervals found from the star stream as it arrives.
//! - [`splice_engine`]: the batch node's bounded buffers and splices on request.
//! - [`product_assembly`]: the product node's row release, with splices put in.
//! - [`product_files`]: the product CSV and AEM writer the product node and the offline run share.
//! - [`writeback`]: the product files' data synced as they grow, not all at the commit.
//! - [`run_outputs`]: files written as `*.partial` and renamed into place when the run
//!   completed; a failed run's `summary.json.partial`.
//! - [`run_summary`]: `summary.json` accumulated row by row as the product is written.
//! - [`one_process`]: all of the above composed in stream order.
//! - [`offline_run`]: `run --offline`: the product written as the smoother releases it, and
//!   the run summary.
//! - [`latency`]: gyro → product latency from the nodes' wall-clock logs.
//! - [`host_tasks`]: the CPU the host's other threads took while latency was measured.
//! - [`supervision`]: the launcher's reading of the nodes' health reports: which node is
//!   stalled, since when, why.

pub mod buffers;
pub mod definitive;
pub mod filter_intake;
pub mod filter_node;
pub mod filter_stream;
pub mod gap_detector;
pub mod host_tasks;
pub mod latency;
pub mod message_conversions;
pub mod offline_run;
pub mod one_process;
pub mod product_assembly;
pub mod product_files;
pub mod quicklook;
pub mod run_outputs;
pub mod run_summary;
pub mod splice_engine;
pub mod supervision;
pub mod writeback;
