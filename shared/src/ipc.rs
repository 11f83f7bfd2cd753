//! The one module that talks to iceoryx2: nodes, topics (a publish-subscribe service plus an
//! event service of the same name for wake-ups) and dead-node cleanup.
//!
//! Every service name is `<instance>/<topic>`, so instances never see each other. Every process
//! opens a topic with the same settings ([`TopicSettings`]), derived from the configuration.

use std::fmt::Debug;
use std::time::Duration;

use iceoryx2::node::NodeView;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use crate::messages::{Event, EventCode, Severity, Source, topic};

/// A payload that can travel over a topic: fixed-size, `#[repr(C)]`, copyable.
pub trait Message: Debug + ZeroCopySend + Copy + 'static {}
impl<T: Debug + ZeroCopySend + Copy + 'static> Message for T {}

/// An IPC failure, with what was being done.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    #[error("{what}: {reason}")]
    Failed { what: String, reason: String },
    /// Another live process already holds this node name.
    #[error("another {name} is already running for this instance (pid {pid}); stop it first")]
    AlreadyRunning { name: String, pid: i64 },
}

fn fail(what: impl Into<String>, e: impl Debug) -> IpcError {
    IpcError::Failed {
        what: what.into(),
        reason: format!("{e:?}"),
    }
}

/// How a topic's services are configured; every process must agree (see [`TopicSettings::for_mode`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TopicSettings {
    /// Samples a subscriber may queue (the recorder sizes for its worst stall).
    pub subscriber_max_buffer: usize,
    /// Lockstep: never drop; a publisher waits for a full subscriber (nothing is lost).
    /// Real time: a full subscriber loses its oldest sample; the publisher never blocks.
    pub lossless: bool,
}

impl TopicSettings {
    /// The settings for real-time or lockstep mode.
    pub fn for_mode(lockstep: bool) -> Self {
        Self {
            subscriber_max_buffer: 4096,
            lossless: lockstep,
        }
    }
}

/// A process's IPC endpoint.
pub struct Ipc {
    node: Node<ipc::Service>,
    instance: String,
    settings: TopicSettings,
}

impl Ipc {
    /// Creates the node `<instance>-<role>` after cleaning up nodes of crashed processes. With
    /// `exclusive`, fails if a live process already has this node name (one plant per instance).
    /// iceoryx2's own signal handling is disabled: the daemons handle SIGINT/SIGTERM themselves.
    pub fn open(
        instance: &str,
        role: &str,
        settings: TopicSettings,
        exclusive: bool,
    ) -> Result<Self, IpcError> {
        let node_name = format!("{instance}-{role}");
        // iceoryx2 warns on stdout that it runs without a config file; that is intended here.
        set_log_level_from_env_or(LogLevel::Error);
        cleanup_dead_nodes();
        if exclusive && let Some(pid) = live_node_pid(&node_name) {
            return Err(IpcError::AlreadyRunning {
                name: node_name,
                pid,
            });
        }
        let name =
            NodeName::new(&node_name).map_err(|e| fail(format!("node name {node_name}"), e))?;
        let node = NodeBuilder::new()
            .name(&name)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| fail("creating iceoryx2 node", e))?;
        Ok(Self {
            node,
            instance: instance.to_owned(),
            settings,
        })
    }

    fn service_name(&self, topic: &str) -> Result<ServiceName, IpcError> {
        let name = format!("{}{}", self.instance, topic);
        ServiceName::new(&name).map_err(|e| fail(format!("service name {name}"), e))
    }

    fn pubsub<T: Message>(
        &self,
        topic: &str,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
        IpcError,
    > {
        let name = self.service_name(topic)?;
        let mut last = None;
        // A crashed publisher may still be counted until its node is cleaned: clean and retry.
        for _ in 0..3 {
            match self
                .node
                .service_builder(&name)
                .publish_subscribe::<T>()
                .max_publishers(4)
                .max_subscribers(8)
                .max_nodes(32)
                .history_size(0)
                .subscriber_max_buffer_size(self.settings.subscriber_max_buffer)
                .enable_safe_overflow(!self.settings.lossless)
                .open_or_create()
            {
                Ok(s) => return Ok(s),
                Err(e) => {
                    last = Some(e);
                    cleanup_dead_nodes();
                    std::thread::sleep(Duration::from_millis(20));
                }
            }
        }
        Err(fail(format!("opening topic {topic}"), last))
    }

    fn event(
        &self,
        topic: &str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, IpcError> {
        let name = self.service_name(topic)?;
        self.node
            .service_builder(&name)
            .event()
            .max_notifiers(16)
            .max_listeners(16)
            .max_nodes(32)
            .open_or_create()
            .map_err(|e| fail(format!("opening event service {topic}"), e))
    }

    /// A notifier on the event service of `topic` (wake-ups without data).
    pub fn notifier(&self, topic: &'static str) -> Result<Notify, IpcError> {
        let notifier = self
            .event(topic)?
            .notifier_builder()
            .create()
            .map_err(|e| fail(format!("notifier on {topic}"), e))?;
        Ok(Notify { notifier, topic })
    }

    /// A listener on the event service of `topic`.
    pub fn listener(&self, topic: &'static str) -> Result<Listen, IpcError> {
        let listener = self
            .event(topic)?
            .listener_builder()
            .create()
            .map_err(|e| fail(format!("listener on {topic}"), e))?;
        Ok(Listen { listener, topic })
    }

    /// A publisher of `T` on `topic`, with a notifier to wake subscribers.
    pub fn publisher<T: Message>(&self, topic: &'static str) -> Result<Pub<T>, IpcError> {
        let strategy = if self.settings.lossless {
            BackpressureStrategy::RetryUntilDelivered
        } else {
            BackpressureStrategy::DiscardData
        };
        let publisher = self
            .pubsub::<T>(topic)?
            .publisher_builder()
            .backpressure_strategy(strategy)
            .create()
            .map_err(|e| fail(format!("publisher on {topic}"), e))?;
        Ok(Pub {
            publisher,
            notify: self.notifier(topic)?,
            topic,
        })
    }

    /// A subscriber of `T` on `topic` queuing up to `buffer` samples, with a listener for wake-ups.
    pub fn subscriber<T: Message>(
        &self,
        topic: &'static str,
        buffer: usize,
    ) -> Result<Sub<T>, IpcError> {
        let subscriber = self
            .pubsub::<T>(topic)?
            .subscriber_builder()
            .buffer_size(buffer.min(self.settings.subscriber_max_buffer))
            .create()
            .map_err(|e| fail(format!("subscriber on {topic}"), e))?;
        Ok(Sub {
            subscriber,
            listen: self.listener(topic)?,
            topic,
        })
    }
}

/// Removes the resources of nodes whose processes died (after `kill -9`).
pub fn cleanup_dead_nodes() {
    let _ = Node::<ipc::Service>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = state {
            let _ = view.try_remove_stale_resources();
        }
        CallbackProgression::Continue
    });
}

/// The pid of a live node named `name`, if any.
pub fn live_node_pid(name: &str) -> Option<i64> {
    let mut pid = None;
    let _ = Node::<ipc::Service>::list(Config::global_config(), |state| {
        if let NodeState::Alive(view) = &state
            && let Some(d) = view.details()
            && d.name().as_str() == name
        {
            pid = Some(i64::from(d.process_id().value()));
            return CallbackProgression::Stop;
        }
        CallbackProgression::Continue
    });
    pid
}

/// The sending side of an event service.
pub struct Notify {
    notifier: Notifier<ipc::Service>,
    topic: &'static str,
}

impl Notify {
    /// Wakes every listener.
    pub fn notify(&self) -> Result<(), IpcError> {
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(|e| fail(format!("notify on {}", self.topic), e))
    }
}

/// The receiving side of an event service.
pub struct Listen {
    listener: Listener<ipc::Service>,
    topic: &'static str,
}

impl Listen {
    /// Waits up to `timeout` for a wake-up (returns at once if one is pending), consuming the
    /// pending notifications. Returns whether one arrived; a signal ends the wait early.
    pub fn wait(&self, timeout: Duration) -> Result<bool, IpcError> {
        let mut woke = false;
        match self.listener.timed_wait(|_| woke = true, timeout) {
            Ok(_) => Ok(woke),
            // A signal (SIGTERM, SIGINT) interrupted the wait: the caller checks for a stop.
            Err(ListenerWaitError::InterruptSignal) => Ok(woke),
            Err(e) => Err(fail(format!("wait on {}", self.topic), e)),
        }
    }

    /// Consumes pending wake-ups without blocking.
    pub fn drain(&self) -> Result<(), IpcError> {
        self.listener
            .try_wait(|_| {})
            .map(|_| ())
            .map_err(|e| fail(format!("wait on {}", self.topic), e))
    }

    /// Waits for a wake-up until CLOCK_MONOTONIC reaches `deadline_ns` (returns at once if one is
    /// pending, or when a stop was requested), then consumes the pending notifications without
    /// blocking. Returns whether one arrived.
    ///
    /// Unlike [`Listen::wait`], whose timeout iceoryx2 gives the socket as `SO_RCVTIMEO` (rounded
    /// up to scheduler ticks, milliseconds), this polls the listener's descriptor with `ppoll`,
    /// whose timeout is a high-resolution timer: the wait ends within microseconds of the deadline.
    pub fn wait_until_ns(&self, deadline_ns: u64) -> Result<bool, IpcError> {
        // SAFETY: the descriptor belongs to the listener, which outlives this call; it is only
        // polled here, never closed or read.
        let fd = unsafe { self.listener.file_descriptor().native_handle() };
        loop {
            let now = crate::timing::mono_ns();
            if now >= deadline_ns || crate::timing::stop_requested() {
                break;
            }
            let left = deadline_ns - now;
            let timeout = libc::timespec {
                tv_sec: (left / 1_000_000_000) as libc::time_t,
                tv_nsec: (left % 1_000_000_000) as libc::c_long,
            };
            let mut poll = libc::pollfd {
                fd,
                events: libc::POLLIN,
                revents: 0,
            };
            // SAFETY: one valid pollfd, a valid timeout, no signal mask change.
            let rc = unsafe { libc::ppoll(&mut poll, 1, &timeout, std::ptr::null()) };
            if rc > 0 && poll.revents & (libc::POLLERR | libc::POLLNVAL) != 0 {
                return Err(fail(
                    format!("wait on {}", self.topic),
                    format!("poll revents {:#x}", poll.revents),
                ));
            }
            if rc >= 0 {
                break;
            }
            let err = std::io::Error::last_os_error();
            // A signal (SIGTERM, SIGINT) interrupted the wait: retry, unless it asked for a stop.
            if err.raw_os_error() != Some(libc::EINTR) {
                return Err(fail(format!("wait on {}", self.topic), err));
            }
        }
        let mut woke = false;
        self.listener
            .try_wait(|_| woke = true)
            .map_err(|e| fail(format!("wait on {}", self.topic), e))?;
        Ok(woke)
    }
}

/// A topic's sending side.
pub struct Pub<T: Debug + ZeroCopySend + 'static> {
    publisher: Publisher<ipc::Service, T, ()>,
    notify: Notify,
    topic: &'static str,
}

impl<T: Message> Pub<T> {
    /// Publishes `value` (written straight into shared memory) and wakes the listeners.
    pub fn send(&self, value: T) -> Result<(), IpcError> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| fail(format!("loan on {}", self.topic), e))?;
        sample
            .write_payload(value)
            .send()
            .map_err(|e| fail(format!("send on {}", self.topic), e))?;
        self.notify.notify()
    }
}

/// A topic's receiving side.
pub struct Sub<T: Debug + ZeroCopySend + 'static> {
    subscriber: Subscriber<ipc::Service, T, ()>,
    listen: Listen,
    topic: &'static str,
}

impl<T: Message> Sub<T> {
    /// The next queued sample, if any (copied out of shared memory).
    pub fn try_recv(&self) -> Result<Option<T>, IpcError> {
        match self.subscriber.receive() {
            Ok(Some(sample)) => Ok(Some(*sample)),
            Ok(None) => Ok(None),
            Err(e) => Err(fail(format!("receive on {}", self.topic), e)),
        }
    }

    /// Waits up to `timeout` for a wake-up; see [`Listen::wait`].
    pub fn wait(&self, timeout: Duration) -> Result<bool, IpcError> {
        self.listen.wait(timeout)
    }

    /// Consumes pending wake-ups without blocking.
    pub fn drain_wakeups(&self) -> Result<(), IpcError> {
        self.listen.drain()
    }

    /// Waits for a wake-up until CLOCK_MONOTONIC reaches `deadline_ns`, precisely; see
    /// [`Listen::wait_until_ns`].
    pub fn wait_until_ns(&self, deadline_ns: u64) -> Result<bool, IpcError> {
        self.listen.wait_until_ns(deadline_ns)
    }
}

/// Names of the live nodes whose name starts with `<instance>-` (to check what is running).
pub fn live_nodes(instance: &str) -> Vec<String> {
    let prefix = format!("{instance}-");
    let mut names = Vec::new();
    let _ = Node::<ipc::Service>::list(Config::global_config(), |state| {
        if let NodeState::Alive(view) = &state
            && let Some(d) = view.details()
            && d.name().as_str().starts_with(&prefix)
        {
            names.push(d.name().as_str().to_owned());
        }
        CallbackProgression::Continue
    });
    names
}

/// A daemon's publisher of events on [`topic::EVENTS`], numbering them and stamping both clocks.
pub struct Events {
    publisher: Pub<Event>,
    source: Source,
    seq: std::cell::Cell<u64>,
}

impl Events {
    /// The events publisher of `source`.
    pub fn open(ipc: &Ipc, source: Source) -> Result<Self, IpcError> {
        Ok(Self {
            publisher: ipc.publisher(topic::EVENTS)?,
            source,
            seq: std::cell::Cell::new(0),
        })
    }

    /// Publishes an event; a failure to publish is logged, never fatal.
    pub fn send(&self, severity: Severity, code: EventCode, text: &str) {
        let mut e = Event::new(self.source, severity, code, text);
        e.seq = self.seq.get();
        self.seq.set(e.seq + 1);
        e.stamp_ns = crate::timing::mono_ns();
        e.stamp_wall_ns = crate::timing::wall_ns();
        if let Err(err) = self.publisher.send(e) {
            tracing::warn!("event not published: {err}");
        }
    }
}
