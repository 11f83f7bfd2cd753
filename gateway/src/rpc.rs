//! The operator-request thread: owns the request-response client (iceoryx2 ports stay on one
//! thread) and serves the HTTP handlers through a bounded channel, one request at a time.

use asv_shared::operator::RequestWire;
use std::time::Duration;

use asv_shared::ipc::{Ipc, IpcError, TopicSettings, live_node_pid};
use asv_shared::messages::{OperatorAckMsg, OperatorRequestMsg, topic};
use asv_shared::operator::Request;
use tokio::sync::{mpsc, oneshot};

/// Longest wait for the plant's answer.
pub const ANSWER_TIMEOUT: Duration = Duration::from_secs(2);
/// Requests waiting for the thread; more are answered 503 at once.
pub const QUEUE: usize = 16;

/// What became of a request.
#[derive(Debug, Clone)]
pub enum Outcome {
    /// The plant answered (accepted or refused).
    Ack(Box<OperatorAckMsg>),
    /// No plant is running, it did not answer in time, or the IPC failed: the text says which.
    Unavailable(String),
}

/// One job for the thread.
pub type Job = (Request, oneshot::Sender<Outcome>);

/// Serves `jobs` until every sender is gone.
pub fn run(instance: &str, mut jobs: mpsc::Receiver<Job>) -> Result<(), IpcError> {
    let ipc = Ipc::open(instance, "gateway-ctl", TopicSettings::real_time())?;
    let client = ipc.client::<OperatorRequestMsg, OperatorAckMsg>(topic::OPERATOR_SERVICE)?;
    let plant = format!("{instance}-plant");
    let mut next_id = (u64::from(std::process::id())) << 32;
    while let Some((request, reply)) = jobs.blocking_recv() {
        next_id += 1;
        let outcome = match live_node_pid(&plant) {
            None => Outcome::Unavailable(format!("no running plant for instance {instance:?}")),
            Some(pid) => match client.call(request.encode(next_id), ANSWER_TIMEOUT) {
                Ok(Some(ack)) => Outcome::Ack(Box::new(ack)),
                Ok(None) => Outcome::Unavailable(format!(
                    "the plant (pid {pid}) did not answer within {ANSWER_TIMEOUT:?}"
                )),
                Err(e) => Outcome::Unavailable(format!("request to the plant failed: {e}")),
            },
        };
        // The HTTP side may have given up; nothing to do then.
        let _ = reply.send(outcome);
    }
    Ok(())
}
