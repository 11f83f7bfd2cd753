//! The one module that talks to iceoryx2: nodes, topics (a publish-subscribe service plus an
//! event service of the same name for wake-ups) and dead-node cleanup.
//!
//! Every service name is `<instance>/<topic>`, so instances never see each other. Every process
//! opens a topic with the same settings ([`TopicSettings`]), derived from the configuration.
//!
//! Every node lives under the installation's private iceoryx2 root ([`ipc_root`]): a directory
//! only its user can enter, and a per-user prefix for the shared memory in `/dev/shm`.

use std::fmt::Debug;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::PathBuf;
use std::sync::OnceLock;
use std::time::Duration;

use iceoryx2::active_request::ActiveRequest;
use iceoryx2::node::{NodeCreationFailure, NodeView};
use iceoryx2::port::client::{Client, RequestSendError};
use iceoryx2::port::listener::{Listener, ListenerCreateError, ListenerWaitError};
use iceoryx2::port::notifier::{Notifier, NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::server::Server;
use iceoryx2::port::subscriber::{Subscriber, SubscriberCreateError};
use iceoryx2::port::update_connections::{ConnectionFailure, UpdateConnections};
use iceoryx2::port::{LoanError, ReceiveError, SendError};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::{EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeCreateError, PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::builder::request_response::{
    RequestResponseOpenError, RequestResponseOpenOrCreateError,
};
use iceoryx2::service::port_factory::client::ClientCreateError;
use iceoryx2::service::port_factory::server::ServerCreateError;
use iceoryx2::service::service_name::ServiceNameError;

use crate::config::RuntimeConfig;
use crate::messages::{Event, EventCode, Severity, Source, topic};

/// A payload that can travel over a topic: fixed-size, `#[repr(C)]`, copyable.
pub trait Message: Debug + ZeroCopySend + Copy + 'static {}
impl<T: Debug + ZeroCopySend + Copy + 'static> Message for T {}

/// An IPC failure: one variant per iceoryx2 operation, each keeping iceoryx2's own error as its
/// source and naming the node or topic it concerns.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The iceoryx2 root directory ([`ipc_root`]) is missing and cannot be made, or another
    /// user could reach it: refused rather than shared.
    #[error("iceoryx2 root {path}: {reason} (set {IPC_ROOT_ENV} to a private directory)")]
    Root { path: String, reason: String },
    /// `<instance>-<role>` is not a valid iceoryx2 node name (too long, or characters iceoryx2
    /// does not allow): choose a shorter or plainer instance name.
    #[error("invalid node name {name:?}: {source}")]
    NodeName {
        name: String,
        source: SemanticStringError,
    },
    /// iceoryx2 could not create the node (permissions on the root or /dev/shm, or resources
    /// removed by another process).
    #[error("creating iceoryx2 node {name}: {source}")]
    NodeCreate {
        name: String,
        source: NodeCreationFailure,
    },
    /// Another live process already holds this node name.
    #[error("another {name} is already running for this instance (pid {pid}); stop it first")]
    AlreadyRunning { name: String, pid: i64 },
    /// `<instance><topic>` is not a valid iceoryx2 service name.
    #[error("invalid service name {name:?}: {source}")]
    ServiceName {
        name: String,
        source: ServiceNameError,
    },
    /// The publish-subscribe service of a topic could neither be opened nor created (transient
    /// errors were retried, see [`is_transient_topic_error`]). Incompatible settings or payload
    /// types mean processes of different builds or modes share the instance.
    #[error("opening topic {topic}: {source}")]
    TopicOpen {
        topic: &'static str,
        source: PublishSubscribeOpenOrCreateError,
    },
    /// The event service of a topic could neither be opened nor created (transient errors were
    /// retried, see [`is_transient_event_error`]).
    #[error("opening event service {topic}: {source}")]
    EventOpen {
        topic: &'static str,
        source: EventOpenOrCreateError,
    },
    /// No publisher could be created on a topic (for example, the service's maximum of
    /// publishers is reached: another process of the same role is running).
    #[error("publisher on {topic}: {source}")]
    PublisherCreate {
        topic: &'static str,
        source: PublisherCreateError,
    },
    /// No subscriber could be created on a topic (for example, its maximum is reached).
    #[error("subscriber on {topic}: {source}")]
    SubscriberCreate {
        topic: &'static str,
        source: SubscriberCreateError,
    },
    /// No listener could be created on a topic's event service.
    #[error("listener on {topic}: {source}")]
    ListenerCreate {
        topic: &'static str,
        source: ListenerCreateError,
    },
    /// No notifier could be created on a topic's event service.
    #[error("notifier on {topic}: {source}")]
    NotifierCreate {
        topic: &'static str,
        source: NotifierCreateError,
    },
    /// No sample could be loaned from the publisher's shared memory (every sample in use).
    #[error("loan on {topic}: {source}")]
    Loan {
        topic: &'static str,
        source: LoanError,
    },
    /// A sample could not be delivered to the subscribers.
    #[error("send on {topic}: {source}")]
    Send {
        topic: &'static str,
        source: SendError,
    },
    /// The listeners of a topic could not be woken.
    #[error("notify on {topic}: {source}")]
    Notify {
        topic: &'static str,
        source: NotifierNotifyError,
    },
    /// The request-response service of a name could neither be opened nor created.
    #[error("opening request-response service {service}: {source}")]
    ServiceOpen {
        service: &'static str,
        source: RequestResponseOpenOrCreateError,
    },
    /// No server port could be created (another server holds the service).
    #[error("server on {service}: {source}")]
    ServerCreate {
        service: &'static str,
        source: ServerCreateError,
    },
    /// No client port could be created (too many clients).
    #[error("client on {service}: {source}")]
    ClientCreate {
        service: &'static str,
        source: ClientCreateError,
    },
    /// A request could not be sent (no memory, too many requests in flight).
    #[error("request on {service}: {source}")]
    RequestSend {
        service: &'static str,
        source: RequestSendError,
    },
    /// A publisher could not reach its new subscribers (history not delivered).
    #[error("updating connections on {topic}: {source}")]
    UpdateConnections {
        topic: &'static str,
        source: ConnectionFailure,
    },
    /// A sample could not be received (too many borrowed, or the connection to a publisher
    /// failed).
    #[error("receive on {topic}: {source}")]
    Receive {
        topic: &'static str,
        source: ReceiveError,
    },
    /// Waiting for a wake-up failed (other than by a signal, which ends the wait normally).
    #[error("wait on {topic}: {source}")]
    Wait {
        topic: &'static str,
        source: ListenerWaitError,
    },
    /// Polling the listener's descriptor for a wake-up failed.
    #[error("polling {topic} for a wake-up: {source}")]
    Poll {
        topic: &'static str,
        source: std::io::Error,
    },
}

/// Attempts at opening a service when the error is transient, and the pause between them.
const OPEN_ATTEMPTS: u32 = 3;
const OPEN_RETRY_PAUSE: Duration = Duration::from_millis(20);

/// Whether opening a topic's publish-subscribe service may succeed if retried after cleaning
/// dead nodes: iceoryx2 documents these as passing conditions.
/// - `ExceedsMaxNumberOfNodes`: a crashed process's node is still counted against `max_nodes`
///   until [`cleanup_dead_nodes`] removes it.
/// - `HangsInCreation` "can be caused by a process that crashed during service creation"; the
///   dead creator's resources are removed by the same cleanup.
/// - `IsMarkedForDestruction`: "when the creation call is repeated with a little delay the
///   service should be recreatable".
///
/// Every other error (permissions, incompatible types or settings, corruption) is final.
pub fn is_transient_topic_error(e: &PublishSubscribeOpenOrCreateError) -> bool {
    use PublishSubscribeOpenError as Open;
    matches!(
        e,
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
            Open::ExceedsMaxNumberOfNodes | Open::HangsInCreation | Open::IsMarkedForDestruction
        ) | PublishSubscribeOpenOrCreateError::PublishSubscribeCreateError(
            PublishSubscribeCreateError::HangsInCreation
        )
    )
}

/// [`is_transient_topic_error`] for event services (the same three conditions).
pub fn is_transient_event_error(e: &EventOpenOrCreateError) -> bool {
    use EventOpenError as Open;
    matches!(
        e,
        EventOpenOrCreateError::EventOpenError(
            Open::ExceedsMaxNumberOfNodes | Open::HangsInCreation | Open::IsMarkedForDestruction
        )
    )
}

/// [`is_transient_topic_error`] for request-response services (the same three conditions).
pub fn is_transient_service_error(e: &RequestResponseOpenOrCreateError) -> bool {
    use RequestResponseOpenError as Open;
    matches!(
        e,
        RequestResponseOpenOrCreateError::RequestResponseOpenError(
            Open::ExceedsMaxNumberOfNodes | Open::HangsInCreation | Open::IsMarkedForDestruction
        )
    )
}

/// Calls `open` up to [`OPEN_ATTEMPTS`] times while it fails with an error `transient` accepts,
/// calling `before_retry` (dead-node cleanup and a short pause) between attempts.
fn retry_transient<S, E>(
    mut open: impl FnMut() -> Result<S, E>,
    transient: fn(&E) -> bool,
    mut before_retry: impl FnMut(),
) -> Result<S, E> {
    let mut attempt = 1;
    loop {
        match open() {
            Err(e) if attempt < OPEN_ATTEMPTS && transient(&e) => {
                before_retry();
                attempt += 1;
            }
            result => return result,
        }
    }
}

fn clean_and_pause() {
    cleanup_dead_nodes();
    std::thread::sleep(OPEN_RETRY_PAUSE);
}

/// How a topic's services are configured; every process must agree (see
/// [`TopicSettings::for_runtime`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TopicSettings {
    /// Samples a subscriber may queue (the recorder sizes for its worst stall).
    pub subscriber_max_buffer: usize,
    /// What a publisher does when a subscriber's queue is full.
    pub delivery: Delivery,
}

/// What a publisher does when a subscriber's queue is full.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// Real time: the full subscriber loses its oldest sample; the publisher never blocks.
    Lossy,
    /// Lockstep: never drop; the publisher waits for the full subscriber (nothing is lost).
    Lossless,
}

impl TopicSettings {
    const SUBSCRIBER_MAX_BUFFER: usize = 4096;

    /// The settings of a real-time run: lossy, publishers never block.
    pub fn real_time() -> Self {
        Self {
            subscriber_max_buffer: Self::SUBSCRIBER_MAX_BUFFER,
            delivery: Delivery::Lossy,
        }
    }

    /// The settings of a lockstep run: lossless.
    pub fn lockstep() -> Self {
        Self {
            delivery: Delivery::Lossless,
            ..Self::real_time()
        }
    }

    /// The settings for the configured timing mode ([`RuntimeConfig::lockstep`]).
    pub fn for_runtime(runtime: &RuntimeConfig) -> Self {
        if runtime.lockstep {
            Self::lockstep()
        } else {
            Self::real_time()
        }
    }
}

/// Samples a topic keeps for subscribers that join later: the settings topic keeps its last
/// sample, so a (re)started controller gets the current settings at once; others keep none.
pub fn history_size(topic: &str) -> usize {
    usize::from(topic == topic::SETTINGS)
}

/// The event service that wakes a request-response server when a client sent a request.
fn wake_topic(service: &'static str) -> &'static str {
    match service {
        topic::OPERATOR_SERVICE => "/asv/operator/wake",
        other => other,
    }
}

/// A process's IPC endpoint.
pub struct Ipc {
    node: Node<ipc::Service>,
    instance: String,
    settings: TopicSettings,
}

/// Whether a node name may be held by several live processes at once.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum NodeClaim {
    Shared,
    Exclusive,
}

impl Ipc {
    /// Creates the node `<instance>-<role>` after cleaning up nodes of crashed processes; other
    /// live processes may use the same name (probes, tools).
    /// iceoryx2's own signal handling is disabled: the daemons handle SIGINT/SIGTERM themselves.
    pub fn open(instance: &str, role: &str, settings: TopicSettings) -> Result<Self, IpcError> {
        Self::open_node(instance, role, settings, NodeClaim::Shared)
    }

    /// [`Ipc::open`] for a role that runs once per instance (plant, controller, recorder):
    /// fails with [`IpcError::AlreadyRunning`] if a live process already has this node name.
    pub fn open_exclusive(
        instance: &str,
        role: &str,
        settings: TopicSettings,
    ) -> Result<Self, IpcError> {
        Self::open_node(instance, role, settings, NodeClaim::Exclusive)
    }

    fn open_node(
        instance: &str,
        role: &str,
        settings: TopicSettings,
        claim: NodeClaim,
    ) -> Result<Self, IpcError> {
        let node_name = format!("{instance}-{role}");
        quiet_logging();
        let config = ipc_config()?;
        cleanup_dead_nodes();
        if claim == NodeClaim::Exclusive
            && let Some(pid) = live_node_pid(&node_name)
        {
            return Err(IpcError::AlreadyRunning {
                name: node_name,
                pid,
            });
        }
        let name = match NodeName::new(&node_name) {
            Ok(name) => name,
            Err(source) => {
                return Err(IpcError::NodeName {
                    name: node_name,
                    source,
                });
            }
        };
        let node = NodeBuilder::new()
            .name(&name)
            .config(config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|source| IpcError::NodeCreate {
                name: node_name,
                source,
            })?;
        restrict_global_segment()?;
        Ok(Self {
            node,
            instance: instance.to_owned(),
            settings,
        })
    }

    fn service_name(&self, topic: &str) -> Result<ServiceName, IpcError> {
        let name = format!("{}{}", self.instance, topic);
        ServiceName::new(&name).map_err(|source| IpcError::ServiceName { name, source })
    }

    fn pubsub<T: Message>(
        &self,
        topic: &'static str,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
        IpcError,
    > {
        let name = self.service_name(topic)?;
        let open = || {
            self.node
                .service_builder(&name)
                .publish_subscribe::<T>()
                .max_publishers(8)
                .max_subscribers(8)
                .max_nodes(32)
                .history_size(history_size(topic))
                .subscriber_max_buffer_size(self.settings.subscriber_max_buffer)
                .enable_safe_overflow(self.settings.delivery == Delivery::Lossy)
                .open_or_create()
        };
        retry_transient(open, is_transient_topic_error, clean_and_pause)
            .map_err(|source| IpcError::TopicOpen { topic, source })
    }

    fn event(
        &self,
        topic: &'static str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, IpcError> {
        let name = self.service_name(topic)?;
        let open = || {
            self.node
                .service_builder(&name)
                .event()
                .max_notifiers(16)
                .max_listeners(16)
                .max_nodes(32)
                .open_or_create()
        };
        retry_transient(open, is_transient_event_error, clean_and_pause)
            .map_err(|source| IpcError::EventOpen { topic, source })
    }

    /// A notifier on the event service of `topic` (wake-ups without data).
    pub fn notifier(&self, topic: &'static str) -> Result<Notify, IpcError> {
        let notifier = self
            .event(topic)?
            .notifier_builder()
            .create()
            .map_err(|source| IpcError::NotifierCreate { topic, source })?;
        Ok(Notify { notifier, topic })
    }

    /// A listener on the event service of `topic`.
    pub fn listener(&self, topic: &'static str) -> Result<Listen, IpcError> {
        let listener = self
            .event(topic)?
            .listener_builder()
            .create()
            .map_err(|source| IpcError::ListenerCreate { topic, source })?;
        Ok(Listen { listener, topic })
    }

    /// A publisher of `T` on `topic`, with a notifier to wake subscribers.
    pub fn publisher<T: Message>(&self, topic: &'static str) -> Result<Pub<T>, IpcError> {
        let strategy = match self.settings.delivery {
            Delivery::Lossless => BackpressureStrategy::RetryUntilDelivered,
            Delivery::Lossy => BackpressureStrategy::DiscardData,
        };
        let publisher = self
            .pubsub::<T>(topic)?
            .publisher_builder()
            .backpressure_strategy(strategy)
            .create()
            .map_err(|source| IpcError::PublisherCreate { topic, source })?;
        Ok(Pub {
            publisher,
            notify: self.notifier(topic)?,
            topic,
        })
    }

    fn request_response<Req: Message + Default, Resp: Message>(
        &self,
        service: &'static str,
    ) -> Result<
        iceoryx2::service::port_factory::request_response::PortFactory<
            ipc::Service,
            Req,
            (),
            Resp,
            (),
        >,
        IpcError,
    > {
        let name = self.service_name(service)?;
        let open = || {
            self.node
                .service_builder(&name)
                .request_response::<Req, Resp>()
                .max_servers(2)
                .max_clients(16)
                .max_nodes(32)
                .max_active_requests_per_client(2)
                .open_or_create()
        };
        retry_transient(open, is_transient_service_error, clean_and_pause)
            .map_err(|source| IpcError::ServiceOpen { service, source })
    }

    /// The server of the request-response `service`, with a listener clients wake.
    pub fn server<Req: Message + Default, Resp: Message>(
        &self,
        service: &'static str,
    ) -> Result<RpcServer<Req, Resp>, IpcError> {
        let server = self
            .request_response::<Req, Resp>(service)?
            .server_builder()
            .create()
            .map_err(|source| IpcError::ServerCreate { service, source })?;
        Ok(RpcServer {
            server,
            wake: self.listener(wake_topic(service))?,
            service,
        })
    }

    /// A client of the request-response `service`.
    pub fn client<Req: Message + Default, Resp: Message>(
        &self,
        service: &'static str,
    ) -> Result<RpcClient<Req, Resp>, IpcError> {
        let client = self
            .request_response::<Req, Resp>(service)?
            .client_builder()
            .create()
            .map_err(|source| IpcError::ClientCreate { service, source })?;
        Ok(RpcClient {
            client,
            wake: self.notifier(wake_topic(service))?,
            service,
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
            .map_err(|source| IpcError::SubscriberCreate { topic, source })?;
        Ok(Sub {
            subscriber,
            listen: self.listener(topic)?,
            topic,
        })
    }
}

/// Keeps iceoryx2 to errors (unless its log level is set in the environment): it warns that it
/// runs without a config file, which is intended here. Called before any other iceoryx2 use.
pub fn quiet_logging() {
    set_log_level_from_env_or(LogLevel::Error);
}

/// The variable naming the installation's iceoryx2 root directory; by default
/// `/tmp/asv-ipc-<euid>` ([`ipc_root`]).
pub const IPC_ROOT_ENV: &str = "ASV_IPC_ROOT";

/// The iceoryx2 root every process of this installation shares: `$ASV_IPC_ROOT`, or
/// `/tmp/asv-ipc-<euid>` (under the units' shared private /tmp, one per stack).
pub fn ipc_root() -> PathBuf {
    match std::env::var_os(IPC_ROOT_ENV) {
        Some(dir) if !dir.is_empty() => PathBuf::from(dir),
        _ => PathBuf::from(format!("/tmp/asv-ipc-{}", euid())),
    }
}

fn euid() -> u32 {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

/// Makes the root (mode 0700) if it is missing, then checks that only this user can reach it:
/// a real directory, not a link, owned by the effective user, no access for group or others.
/// A root another user made first, or one they can write into, is refused: they could plant
/// services, node records and event sockets the daemons would then trust.
pub fn ensure_private_dir(dir: &std::path::Path) -> Result<(), String> {
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(format!("cannot create it: {e}")),
    }
    let meta = std::fs::symlink_metadata(dir).map_err(|e| format!("cannot inspect it: {e}"))?;
    if !meta.file_type().is_dir() {
        return Err("is not a directory (a symbolic link or a file is refused)".into());
    }
    if meta.uid() != euid() {
        return Err(format!(
            "is owned by uid {}, not by this user (uid {})",
            meta.uid(),
            euid()
        ));
    }
    if meta.mode() & 0o077 != 0 {
        return Err(format!(
            "has mode {:04o}: group and others must have no access (chmod 700)",
            meta.mode() & 0o7777
        ));
    }
    Ok(())
}

/// The iceoryx2 configuration of every node: the private root ([`ipc_root`], checked once per
/// process) and the shared-memory prefix `asv<euid>_`, so another user's segments in
/// `/dev/shm` never share names with ours (iceoryx2 makes ours 0600 whatever the umask).
fn ipc_config() -> Result<&'static Config, IpcError> {
    static CONFIG: OnceLock<Result<Config, String>> = OnceLock::new();
    let root = ipc_root();
    CONFIG
        .get_or_init(|| private_config(&root))
        .as_ref()
        .map_err(|reason| IpcError::Root {
            path: root.display().to_string(),
            reason: reason.clone(),
        })
}

fn private_config(root: &std::path::Path) -> Result<Config, String> {
    ensure_private_dir(root)?;
    let bytes = root.as_os_str().as_encoded_bytes();
    // iceoryx2 puts its event sockets in the root: their paths (root, prefix, a 39-digit id)
    // must fit a socket address of 108 bytes.
    if bytes.len() > 56 {
        return Err(format!(
            "its path is {} bytes long; at most 56 leave room for iceoryx2's socket names",
            bytes.len()
        ));
    }
    let mut config = Config::default();
    let path = iceoryx2::prelude::Path::new(bytes)
        .map_err(|e| format!("not a path iceoryx2 accepts: {e}"))?;
    config.global.set_root_path(&path);
    config.global.prefix =
        FileName::new(format!("asv{}_", euid()).as_bytes()).map_err(|e| format!("prefix: {e}"))?;
    Ok(config)
}

/// Where iceoryx2 keeps its shared memory.
const SHM_DIR: &str = "/dev/shm";

/// iceoryx2 makes its one global management segment (`<prefix>node.<version>.global_mgmt`, a
/// counter from which it numbers nodes) readable and writable by every user, whatever the
/// umask. Ours carries our per-user prefix, so only our user needs it: it is made 0600 once the
/// node that opened or created it exists. One another user made first under our prefix (to
/// change our node numbering) is refused, naming it.
fn restrict_global_segment() -> Result<(), IpcError> {
    let Ok(config) = ipc_config() else {
        return Ok(());
    };
    let prefix = String::from_utf8_lossy(config.global.prefix.as_bytes()).into_owned();
    let refuse = |path: &std::path::Path, reason: String| IpcError::Root {
        path: path.display().to_string(),
        reason,
    };
    let Ok(entries) = std::fs::read_dir(SHM_DIR) else {
        return Ok(());
    };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if !(name.starts_with(&prefix) && name.ends_with(".global_mgmt")) {
            continue;
        }
        let path = entry.path();
        let Ok(meta) = std::fs::symlink_metadata(&path) else {
            continue; // removed meanwhile
        };
        if meta.uid() != euid() {
            return Err(refuse(
                &path,
                format!(
                    "iceoryx2's global segment under our prefix is owned by uid {}, not by us",
                    meta.uid()
                ),
            ));
        }
        if meta.mode() & 0o077 != 0 {
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600))
                .map_err(|e| refuse(&path, format!("cannot make it 0600: {e}")))?;
        }
    }
    Ok(())
}

/// Removes the resources of nodes whose processes died (after `kill -9`).
pub fn cleanup_dead_nodes() {
    let Ok(config) = ipc_config() else { return };
    let _ = Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            let _ = view.try_remove_stale_resources();
        }
        CallbackProgression::Continue
    });
}

/// The pid of a live node named `name`, if any.
pub fn live_node_pid(name: &str) -> Option<i64> {
    let mut pid = None;
    let config = ipc_config().ok()?;
    let _ = Node::<ipc::Service>::list(config, |state| {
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
            .map_err(|source| IpcError::Notify {
                topic: self.topic,
                source,
            })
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
            Err(source) => Err(IpcError::Wait {
                topic: self.topic,
                source,
            }),
        }
    }

    /// Consumes pending wake-ups without blocking.
    pub fn drain(&self) -> Result<(), IpcError> {
        self.listener
            .try_wait(|_| {})
            .map(|_| ())
            .map_err(|source| IpcError::Wait {
                topic: self.topic,
                source,
            })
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
                return Err(IpcError::Poll {
                    topic: self.topic,
                    source: std::io::Error::other(format!("revents {:#x}", poll.revents)),
                });
            }
            if rc >= 0 {
                break;
            }
            let err = std::io::Error::last_os_error();
            // A signal (SIGTERM, SIGINT) interrupted the wait: retry, unless it asked for a stop.
            if err.raw_os_error() != Some(libc::EINTR) {
                return Err(IpcError::Poll {
                    topic: self.topic,
                    source: err,
                });
            }
        }
        let mut woke = false;
        self.listener
            .try_wait(|_| woke = true)
            .map_err(|source| IpcError::Wait {
                topic: self.topic,
                source,
            })?;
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
            .map_err(|source| IpcError::Loan {
                topic: self.topic,
                source,
            })?;
        sample
            .write_payload(value)
            .send()
            .map_err(|source| IpcError::Send {
                topic: self.topic,
                source,
            })?;
        self.notify.notify()
    }
}

impl<T: Message> Pub<T> {
    /// Connects subscribers that joined since the last send and hands them the topic's history
    /// (see [`history_size`]); a send does this too.
    pub fn update_connections(&self) -> Result<(), IpcError> {
        self.publisher
            .update_connections()
            .map_err(|source| IpcError::UpdateConnections {
                topic: self.topic,
                source,
            })
    }
}

/// The serving side of a request-response service: requests in, one response each.
pub struct RpcServer<Req: Debug + ZeroCopySend + 'static, Resp: Debug + ZeroCopySend + 'static> {
    server: Server<ipc::Service, Req, (), Resp, ()>,
    wake: Listen,
    service: &'static str,
}

/// A request received by an [`RpcServer`], to be answered with [`Incoming::respond`].
pub struct Incoming<Req: Debug + ZeroCopySend + 'static, Resp: Debug + ZeroCopySend + 'static> {
    active: ActiveRequest<ipc::Service, Req, (), Resp, ()>,
    service: &'static str,
}

impl<Req: Message + Default, Resp: Message> Incoming<Req, Resp> {
    /// The request (copied out of shared memory).
    pub fn request(&self) -> Req {
        *self.active.payload()
    }

    /// Sends the one response (a client that gave up no longer receives it; not an error).
    pub fn respond(self, response: Resp) -> Result<(), IpcError> {
        if !self.active.is_connected() {
            return Ok(());
        }
        self.active
            .send_copy(response)
            .map_err(|source| IpcError::Send {
                topic: self.service,
                source,
            })
    }
}

impl<Req: Message + Default, Resp: Message> RpcServer<Req, Resp> {
    /// The next request, if any.
    pub fn try_receive(&self) -> Result<Option<Incoming<Req, Resp>>, IpcError> {
        match self.server.receive() {
            Ok(Some(active)) => Ok(Some(Incoming {
                active,
                service: self.service,
            })),
            Ok(None) => Ok(None),
            Err(source) => Err(IpcError::Receive {
                topic: self.service,
                source,
            }),
        }
    }

    /// Waits up to `timeout` for a client's wake-up; see [`Listen::wait`].
    pub fn wait(&self, timeout: Duration) -> Result<bool, IpcError> {
        self.wake.wait(timeout)
    }
}

/// The calling side of a request-response service.
pub struct RpcClient<Req: Debug + ZeroCopySend + 'static, Resp: Debug + ZeroCopySend + 'static> {
    client: Client<ipc::Service, Req, (), Resp, ()>,
    wake: Notify,
    service: &'static str,
}

impl<Req: Message + Default, Resp: Message> RpcClient<Req, Resp> {
    /// Sends `request` and waits up to `timeout` for its response; `None` when none came (no
    /// server, or it did not answer in time).
    pub fn call(&self, request: Req, timeout: Duration) -> Result<Option<Resp>, IpcError> {
        let deadline = std::time::Instant::now() + timeout;
        let pending = self
            .client
            .send_copy(request)
            .map_err(|source| IpcError::RequestSend {
                service: self.service,
                source,
            })?;
        self.wake.notify()?;
        loop {
            match pending.receive() {
                Ok(Some(response)) => return Ok(Some(*response)),
                Ok(None) if std::time::Instant::now() < deadline => {
                    // Responses come with no wake-up of their own: poll at a fine grain (an
                    // operator tool, not a loop).
                    std::thread::sleep(Duration::from_micros(200));
                }
                Ok(None) => return Ok(None),
                Err(source) => {
                    return Err(IpcError::Receive {
                        topic: self.service,
                        source,
                    });
                }
            }
        }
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
            Err(source) => Err(IpcError::Receive {
                topic: self.topic,
                source,
            }),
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
    let Ok(config) = ipc_config() else {
        return names;
    };
    let _ = Node::<ipc::Service>::list(config, |state| {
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
        self.publish(Event::new(self.source, severity, code, text));
    }

    /// Publishes an event whose text is formatted in place, without allocating (for the loops).
    pub fn send_fmt(&self, severity: Severity, code: EventCode, text: std::fmt::Arguments<'_>) {
        let mut e = Event::new(self.source, severity, code, "");
        let _ = std::fmt::Write::write_fmt(&mut e, text);
        self.publish(e);
    }

    /// Reports one occurrence of something that may flood (a refused message) through `limiter`:
    /// at most one event per its interval, carrying the number held back since the last one.
    pub fn send_limited(
        &self,
        limiter: &mut crate::timing::ReportLimiter,
        now_ns: u64,
        severity: Severity,
        code: EventCode,
        what: &dyn std::fmt::Display,
    ) {
        if let Some(held_back) = limiter.admit(now_ns) {
            tracing::warn!(held_back, "{what}");
            self.send_fmt(
                severity,
                code,
                format_args!("+{held_back} since last report; {what}"),
            );
        }
    }

    fn publish(&self, mut e: Event) {
        e.seq = self.seq.get();
        self.seq.set(e.seq + 1);
        e.stamp_ns = crate::timing::mono_ns();
        e.stamp_wall_ns = crate::timing::wall_ns();
        if let Err(err) = self.publisher.send(e) {
            tracing::warn!("event not published: {err}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_documented_passing_conditions_are_transient() {
        use PublishSubscribeOpenOrCreateError as Topic;
        for open in [
            PublishSubscribeOpenError::ExceedsMaxNumberOfNodes,
            PublishSubscribeOpenError::HangsInCreation,
            PublishSubscribeOpenError::IsMarkedForDestruction,
        ] {
            assert!(is_transient_topic_error(&Topic::PublishSubscribeOpenError(
                open
            )));
        }
        for open in [
            PublishSubscribeOpenError::IncompatibleTypes,
            PublishSubscribeOpenError::IncompatibleOverflowBehavior,
            PublishSubscribeOpenError::InsufficientPermissions,
            PublishSubscribeOpenError::ServiceInCorruptedState,
            PublishSubscribeOpenError::DoesNotSupportRequestedAmountOfPublishers,
        ] {
            assert!(!is_transient_topic_error(
                &Topic::PublishSubscribeOpenError(open)
            ));
        }
        assert!(is_transient_topic_error(
            &Topic::PublishSubscribeCreateError(PublishSubscribeCreateError::HangsInCreation)
        ));
        assert!(!is_transient_topic_error(
            &Topic::PublishSubscribeCreateError(
                PublishSubscribeCreateError::InsufficientPermissions
            )
        ));
        assert!(!is_transient_topic_error(&Topic::SystemInFlux));

        use EventOpenOrCreateError as Ev;
        assert!(is_transient_event_error(&Ev::EventOpenError(
            EventOpenError::ExceedsMaxNumberOfNodes
        )));
        assert!(!is_transient_event_error(&Ev::EventOpenError(
            EventOpenError::IncompatibleAttributes
        )));
    }

    /// Opens that fail with the errors in `errors`, in order, then succeed.
    fn scripted(
        errors: Vec<PublishSubscribeOpenError>,
    ) -> (
        impl FnMut() -> Result<(), PublishSubscribeOpenOrCreateError>,
        std::rc::Rc<std::cell::Cell<u32>>,
    ) {
        let calls = std::rc::Rc::new(std::cell::Cell::new(0));
        let counter = calls.clone();
        let open = move || {
            let k = counter.get();
            counter.set(k + 1);
            match errors.get(k as usize) {
                Some(&e) => Err(PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(e)),
                None => Ok(()),
            }
        };
        (open, calls)
    }

    #[test]
    fn transient_open_errors_are_retried_a_bounded_number_of_times() {
        let dead_node = PublishSubscribeOpenError::ExceedsMaxNumberOfNodes;
        let mut cleanups = 0;
        let (open, calls) = scripted(vec![dead_node]);
        let r = retry_transient(open, is_transient_topic_error, || cleanups += 1);
        assert!(r.is_ok());
        assert_eq!((calls.get(), cleanups), (2, 1));

        let (open, calls) = scripted(vec![dead_node; 10]);
        let r = retry_transient(open, is_transient_topic_error, || {});
        assert!(r.is_err());
        assert_eq!(calls.get(), OPEN_ATTEMPTS);
    }

    #[test]
    fn final_open_errors_are_not_retried() {
        let mut cleanups = 0;
        let (open, calls) = scripted(vec![PublishSubscribeOpenError::IncompatibleTypes]);
        let r = retry_transient(open, is_transient_topic_error, || cleanups += 1);
        assert_eq!(
            r,
            Err(
                PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                    PublishSubscribeOpenError::IncompatibleTypes
                )
            )
        );
        assert_eq!((calls.get(), cleanups), (1, 0));
    }

    #[test]
    fn errors_keep_the_iceoryx2_source_and_name_the_topic() {
        use std::error::Error;
        let e = IpcError::Send {
            topic: topic::STATE,
            source: SendError::ConnectionCorrupted,
        };
        assert!(e.to_string().contains(topic::STATE));
        let source = e.source().and_then(|s| s.downcast_ref::<SendError>());
        assert_eq!(source, Some(&SendError::ConnectionCorrupted));
    }

    #[test]
    fn settings_follow_the_timing_mode() {
        let mut rt = crate::config::Config::default().runtime;
        rt.lockstep = false;
        assert_eq!(TopicSettings::for_runtime(&rt).delivery, Delivery::Lossy);
        rt.lockstep = true;
        assert_eq!(TopicSettings::for_runtime(&rt), TopicSettings::lockstep());
        assert_eq!(TopicSettings::lockstep().delivery, Delivery::Lossless);
    }
}
