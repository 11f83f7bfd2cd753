//! Operator requests: what an operator may ask of a running system, and the settings they change.
//!
//! One typed [`Request`] serves every front end (`asv ctl`, scripted `[[operator]]` entries in a
//! config, later the network gateway and the shore link). [`Settings`] is the controller's part
//! of the desired state (law, gains, reference); [`Settings::apply`] is the one pure function
//! that checks a request and yields the new settings, so a refused request changes nothing and a
//! run with scripted requests is reproducible. Modes (`auto`, `hold`, `estop`) belong to the
//! plant's supervisor, which owns everything that touches thrust.
//!
//! Requests and settings are plain data of fixed size (`Copy`, no heap), so they can travel over
//! zero-copy IPC; only a [`Refusal`]'s text is built on demand.

use std::fmt::{self, Write as _};
use std::path::Path;

use serde::Deserialize;

use crate::config::{ConfigError, ControllerConfig, LawKind, ReferenceConfig};

/// Most waypoints in one route.
pub const MAX_WAYPOINTS: usize = 64;
/// Most gain changes in one request.
pub const MAX_GAIN_CHANGES: usize = 16;
/// Largest waypoint file read (bytes); a longer one is refused before parsing.
pub const MAX_ROUTE_FILE_BYTES: u64 = 64 << 10;
/// Largest |x| and |y| of a waypoint (m), as the controller's envelope.
pub const MAX_WAYPOINT_POSITION_M: f64 = 1e7;
/// Largest leg speed (m/s).
pub const MAX_LEG_SPEED_M_S: f64 = 10.0;
/// Largest arrival radius (m).
pub const MAX_ARRIVAL_RADIUS_M: f64 = 1000.0;

/// The modes an operator can ask for. The watchdog's `safe` and `diverged` are not requests.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OperatorMode {
    /// Track the active reference.
    Auto,
    /// Keep the pose where hold was entered (zero velocity reference).
    Hold,
    /// Zero thrust from the next physics substep, whatever the controller sends; latched until
    /// an explicit `auto` or `hold`.
    Estop,
}

impl OperatorMode {
    pub const ALL: [Self; 3] = [Self::Auto, Self::Hold, Self::Estop];

    pub fn name(self) -> &'static str {
        match self {
            Self::Auto => "auto",
            Self::Hold => "hold",
            Self::Estop => "estop",
        }
    }
}

/// Who sent a request: an IPC client (`asv ctl`, later the gateway) or the config's
/// `[[operator]]` script (`OperatorAuditMsg::source`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum RequestSource {
    Client = 0,
    Script = 1,
}

impl RequestSource {
    pub const ALL: [Self; 2] = [Self::Client, Self::Script];

    pub fn name(self) -> &'static str {
        match self {
            Self::Client => "client",
            Self::Script => "script",
        }
    }

    pub fn from_u32(v: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|s| *s as u32 == v)
    }
}

/// Whether a scripted request at `at_s` is due at plant time `t_s`: a nanosecond of slack, as
/// plant time is a sum of steps and `at_s` a decimal. The one test of every player.
pub fn is_due(at_s: f64, t_s: f64) -> bool {
    at_s <= t_s + 1e-9
}

/// One leg's end point and the speed to fly the leg at.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Waypoint {
    /// Earth-fixed position (m).
    pub x: f64,
    pub y: f64,
    /// Heading to hold along the leg (rad).
    pub psi: f64,
    /// Cruise speed along the leg (m/s).
    pub speed: f64,
}

/// A waypoint route: straight legs from the pose where it starts through each waypoint in
/// order; a waypoint counts as reached within `arrival_radius_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Route {
    points: [Waypoint; MAX_WAYPOINTS],
    len: usize,
    pub arrival_radius_m: f64,
}

impl Route {
    /// A checked route (see [`Refusal`] for what is refused).
    pub fn new(points: &[Waypoint], arrival_radius_m: f64) -> Result<Self, Refusal> {
        if points.is_empty() || points.len() > MAX_WAYPOINTS {
            return Err(Refusal::WaypointCount {
                count: points.len(),
            });
        }
        for (index, p) in points.iter().enumerate() {
            let bad = |field| Refusal::Waypoint { index, field };
            for (field, v) in [("x", p.x), ("y", p.y)] {
                if !v.is_finite() || v.abs() > MAX_WAYPOINT_POSITION_M {
                    return Err(bad(field));
                }
            }
            if !p.psi.is_finite() {
                return Err(bad("psi"));
            }
            if !(p.speed > 0.0 && p.speed <= MAX_LEG_SPEED_M_S) {
                return Err(bad("speed"));
            }
        }
        if !(arrival_radius_m > 0.0 && arrival_radius_m <= MAX_ARRIVAL_RADIUS_M) {
            return Err(Refusal::ArrivalRadius);
        }
        let mut route = Self {
            points: [Waypoint::default(); MAX_WAYPOINTS],
            len: points.len(),
            arrival_radius_m,
        };
        route.points[..points.len()].copy_from_slice(points);
        Ok(route)
    }

    /// The waypoints in order.
    pub fn points(&self) -> &[Waypoint] {
        &self.points[..self.len]
    }

    /// A route from TOML: `arrival_radius_m = R` and `[[waypoint]]` tables with `x`, `y`, `psi`,
    /// `speed`.
    pub fn from_toml(text: &str) -> Result<Self, Refusal> {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct File {
            arrival_radius_m: f64,
            waypoint: Vec<Waypoint>,
        }
        // Count the tables before materialising them, so 10⁶ points cost nothing.
        let tables = text.matches("[[waypoint]]").count();
        if tables > MAX_WAYPOINTS {
            return Err(Refusal::WaypointCount { count: tables });
        }
        let f: File = toml::from_str(text).map_err(|e| Refusal::RouteFile {
            reason: RouteFileError::Parse(e.message().chars().take(96).collect()),
        })?;
        Self::new(&f.waypoint, f.arrival_radius_m)
    }

    /// Reads a route file of at most [`MAX_ROUTE_FILE_BYTES`].
    pub fn load(path: &Path) -> Result<Self, Refusal> {
        let file_error = |reason| Refusal::RouteFile { reason };
        let len = std::fs::metadata(path)
            .map_err(|e| file_error(RouteFileError::Io(e.kind())))?
            .len();
        if len > MAX_ROUTE_FILE_BYTES {
            return Err(file_error(RouteFileError::TooLarge { bytes: len }));
        }
        let text =
            std::fs::read_to_string(path).map_err(|e| file_error(RouteFileError::Io(e.kind())))?;
        Self::from_toml(&text)
    }
}

/// What a route file could not give.
#[derive(Debug, Clone, PartialEq)]
pub enum RouteFileError {
    Io(std::io::ErrorKind),
    TooLarge { bytes: u64 },
    Parse(String),
}

/// A new reference for the controller.
#[allow(clippy::large_enum_variant)] // fixed size on purpose: no heap, IPC-ready
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ReferenceRequest {
    /// Eq. 27 with the paper's parameters, in plant time.
    Paper,
    /// Hold a pose `[x m, y m, psi rad]`.
    Station { eta_d: [f64; 3] },
    /// Fly a waypoint route, starting from the pose at the time it takes effect.
    Route(Route),
}

/// A gain an operator may change.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GainKey {
    /// Sliding-surface gain λ (per axis).
    Lambda,
    /// Super-twisting k1 of the active law (per axis).
    K1,
    /// Super-twisting k2 of the active law (per axis).
    K2,
    /// MPC prediction horizon t_d (s, scalar).
    TdS,
    /// lmpc position weight (scalar).
    LmpcQ,
    /// lmpc velocity weight (scalar).
    LmpcQd,
    /// lmpc input weight (scalar).
    LmpcRw,
}

impl GainKey {
    pub const ALL: [Self; 7] = [
        Self::Lambda,
        Self::K1,
        Self::K2,
        Self::TdS,
        Self::LmpcQ,
        Self::LmpcQd,
        Self::LmpcRw,
    ];

    /// The key as written in `asv ctl gains KEY=VALUE`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Lambda => "lambda",
            Self::K1 => "k1",
            Self::K2 => "k2",
            Self::TdS => "t_d",
            Self::LmpcQ => "lmpc.q",
            Self::LmpcQd => "lmpc.qd",
            Self::LmpcRw => "lmpc.r_w",
        }
    }

    /// Whether the gain has one value per axis.
    pub fn per_axis(self) -> bool {
        matches!(self, Self::Lambda | Self::K1 | Self::K2)
    }
}

/// The axis names accepted after a per-axis key (`k2.surge`); none means every axis.
pub const AXES: [&str; 3] = ["surge", "sway", "yaw"];

/// One gain change: `key[.axis] = value`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GainChange {
    pub key: GainKey,
    /// 0 surge, 1 sway, 2 yaw; `None` sets every axis.
    pub axis: Option<usize>,
    pub value: f64,
}

/// Up to [`MAX_GAIN_CHANGES`] gain changes applied together (all or none).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GainChanges {
    items: [GainChange; MAX_GAIN_CHANGES],
    len: usize,
}

impl GainChanges {
    pub fn new(changes: &[GainChange]) -> Result<Self, Refusal> {
        if changes.is_empty() || changes.len() > MAX_GAIN_CHANGES {
            return Err(Refusal::GainCount {
                count: changes.len(),
            });
        }
        let blank = GainChange {
            key: GainKey::Lambda,
            axis: None,
            value: 0.0,
        };
        let mut items = [blank; MAX_GAIN_CHANGES];
        items[..changes.len()].copy_from_slice(changes);
        Ok(Self {
            items,
            len: changes.len(),
        })
    }

    pub fn as_slice(&self) -> &[GainChange] {
        &self.items[..self.len]
    }
}

/// One operator request.
#[allow(clippy::large_enum_variant)] // fixed size on purpose: no heap, IPC-ready
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Request {
    /// Change nothing; answer with the status.
    Status,
    Mode(OperatorMode),
    Law(LawKind),
    Reference(ReferenceRequest),
    Gains(GainChanges),
}

impl Request {
    /// The request in the text grammar, a route summarised (for the audit trail and events).
    pub fn summary(&self) -> String {
        let mut s = String::new();
        let _ = match self {
            Self::Status => write!(s, "status"),
            Self::Mode(m) => write!(s, "mode {}", m.name()),
            Self::Law(l) => write!(s, "law {l}"),
            Self::Reference(ReferenceRequest::Paper) => write!(s, "reference paper"),
            Self::Reference(ReferenceRequest::Station { eta_d: [x, y, psi] }) => {
                write!(s, "reference station {x} {y} {psi}")
            }
            Self::Reference(ReferenceRequest::Route(r)) => write!(
                s,
                "reference waypoints ({} points, arrival radius {} m)",
                r.points().len(),
                r.arrival_radius_m
            ),
            Self::Gains(g) => {
                s.push_str("gains");
                for c in g.as_slice() {
                    let _ = write!(s, " {}", c.key.name());
                    if let Some(a) = c.axis {
                        let _ = write!(s, ".{}", AXES[a]);
                    }
                    let _ = write!(s, "={}", c.value);
                }
                Ok(())
            }
        };
        s
    }

    /// Parses the text form shared by `asv ctl` arguments and `[[operator]] request = "…"`:
    /// `status`, `mode auto|hold|estop`, `law NAME`, `reference paper`,
    /// `reference station X Y PSI`, `reference waypoints FILE`, `gains KEY=VALUE…`.
    pub fn parse(text: &str) -> Result<Self, Refusal> {
        let words: Vec<&str> = text.split_whitespace().collect();
        Self::parse_words(&words)
    }

    /// [`Request::parse`] on words already split (command-line arguments).
    pub fn parse_words(words: &[&str]) -> Result<Self, Refusal> {
        let syntax = || Refusal::Syntax;
        match words {
            ["status"] => Ok(Self::Status),
            ["mode", m] => OperatorMode::ALL
                .into_iter()
                .find(|x| x.name() == *m)
                .map(Self::Mode)
                .ok_or(Refusal::UnknownMode),
            ["law", name] => name
                .parse::<LawKind>()
                .map(Self::Law)
                .map_err(|_| Refusal::UnknownLaw),
            ["reference", "paper"] => Ok(Self::Reference(ReferenceRequest::Paper)),
            ["reference", "station", x, y, psi] => {
                let mut eta_d = [0.0; 3];
                for (slot, w) in eta_d.iter_mut().zip([x, y, psi]) {
                    *slot = w.parse().map_err(|_| syntax())?;
                }
                let station = Self::Reference(ReferenceRequest::Station { eta_d });
                station.check()?;
                Ok(station)
            }
            ["reference", "waypoints", file] => Ok(Self::Reference(ReferenceRequest::Route(
                Route::load(Path::new(file))?,
            ))),
            ["gains", pairs @ ..] if !pairs.is_empty() => {
                if pairs.len() > MAX_GAIN_CHANGES {
                    return Err(Refusal::GainCount { count: pairs.len() });
                }
                let mut changes = [GainChange {
                    key: GainKey::Lambda,
                    axis: None,
                    value: 0.0,
                }; MAX_GAIN_CHANGES];
                for (slot, pair) in changes.iter_mut().zip(pairs) {
                    *slot = parse_gain(pair)?;
                }
                Ok(Self::Gains(GainChanges::new(&changes[..pairs.len()])?))
            }
            _ => Err(syntax()),
        }
    }

    /// The checks that need no settings: finite station pose (routes and gain lists are
    /// checked when built).
    pub fn check(&self) -> Result<(), Refusal> {
        if let Self::Reference(ReferenceRequest::Station { eta_d }) = self {
            let limits = [MAX_WAYPOINT_POSITION_M, MAX_WAYPOINT_POSITION_M, f64::MAX];
            if eta_d
                .iter()
                .zip(limits)
                .any(|(v, l)| !v.is_finite() || v.abs() > l)
            {
                return Err(Refusal::StationPose);
            }
        }
        Ok(())
    }
}

fn parse_gain(pair: &str) -> Result<GainChange, Refusal> {
    let (name, value) = pair.split_once('=').ok_or(Refusal::Syntax)?;
    let value: f64 = value.trim().parse().map_err(|_| Refusal::Syntax)?;
    let (key_name, axis) = match name.rsplit_once('.') {
        Some((k, a)) if AXES.contains(&a) => (k, AXES.iter().position(|x| *x == a)),
        _ => (name, None),
    };
    let key = GainKey::ALL
        .into_iter()
        .find(|k| k.name() == key_name)
        .ok_or(Refusal::UnknownGain)?;
    if axis.is_some() && !key.per_axis() {
        return Err(Refusal::UnknownGain);
    }
    Ok(GainChange { key, axis, value })
}

/// The controller's desired settings: what operator requests change. `seq` counts accepted
/// changes (0: as configured), so a controller can tell which settings it runs with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    pub seq: u64,
    /// Law and gains (the config's controller section with the changes applied).
    pub controller: ControllerConfig,
    /// The active reference; `None`: the configured one.
    pub reference: Option<ReferenceRequest>,
}

impl Settings {
    /// The settings a validated configuration starts with.
    pub fn from_config(cfg: &crate::Config) -> Self {
        Self {
            seq: 0,
            controller: cfg.controller,
            reference: None,
        }
    }

    /// The settings after `request`, for a control period of `period_s`; `Ok(None)` when the
    /// request is not a settings change (status, modes). A refused request leaves `self` as is.
    pub fn apply(&self, request: &Request, period_s: f64) -> Result<Option<Self>, Refusal> {
        request.check()?;
        let mut next = *self;
        match request {
            Request::Status | Request::Mode(_) => return Ok(None),
            Request::Law(law) => next.controller.law = *law,
            Request::Reference(r) => next.reference = Some(*r),
            Request::Gains(changes) => {
                for change in changes.as_slice() {
                    next.set_gain(change)?;
                }
                next.controller
                    .validate(period_s)
                    .map_err(|e| Refusal::Gain(GainError::from(e)))?;
            }
        }
        next.seq += 1;
        Ok(Some(next))
    }

    fn set_gain(&mut self, change: &GainChange) -> Result<(), Refusal> {
        let c = &mut self.controller;
        let law = c.law;
        let twisting = match law {
            LawKind::Stsmc => Some(&mut c.stsmc),
            LawKind::MpStsmc | LawKind::MpStsmcQp => Some(&mut c.mp_stsmc),
            LawKind::SmMpc | LawKind::Lmpc | LawKind::Cmpc => None,
        };
        let per_axis: Option<&mut [f64; 3]> = match change.key {
            GainKey::Lambda => Some(&mut c.lambda),
            GainKey::K1 | GainKey::K2 => {
                let t = twisting.ok_or(Refusal::NoSuperTwisting { law })?;
                Some(if change.key == GainKey::K1 {
                    &mut t.k1
                } else {
                    &mut t.k2
                })
            }
            GainKey::TdS => {
                c.t_d_s = change.value;
                None
            }
            GainKey::LmpcQ => {
                c.lmpc.q = change.value;
                None
            }
            GainKey::LmpcQd => {
                c.lmpc.qd = change.value;
                None
            }
            GainKey::LmpcRw => {
                c.lmpc.r_w = change.value;
                None
            }
        };
        if let Some(values) = per_axis {
            match change.axis {
                Some(i) => values[i] = change.value,
                None => *values = [change.value; 3],
            }
        }
        Ok(())
    }

    /// The reference configuration a request names, if it is one of the config's kinds.
    pub fn reference_config(r: &ReferenceRequest) -> Option<ReferenceConfig> {
        match r {
            ReferenceRequest::Paper => Some(ReferenceConfig::paper()),
            ReferenceRequest::Station { eta_d } => {
                Some(ReferenceConfig::StationKeeping { eta_d: *eta_d })
            }
            ReferenceRequest::Route(_) => None,
        }
    }
}

/// One `[[operator]]` entry, parsed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScriptedRequest {
    /// Plant time from which it applies (s).
    pub at_s: f64,
    pub request: Request,
}

/// A request of the script that fell due, and what it did to the settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ScriptStep {
    pub at_s: f64,
    pub request: Request,
    /// The new settings (`Ok(None)` for a mode or status request); a config's script was
    /// checked at load, so a refusal means the settings were changed from elsewhere too.
    pub outcome: Result<Option<Settings>, Refusal>,
}

/// A run's `[[operator]]` script being played: each request applies at the first control step
/// whose plant time reaches its `at_s`, in order, through [`Settings::apply`] — the way `asv sim`,
/// the lockstep plant and real time all apply it, so runs with requests are reproducible.
/// Built once; playing it does not allocate (except the text of a refusal).
#[derive(Debug, Clone, PartialEq)]
pub struct OperatorScript {
    entries: Vec<ScriptedRequest>,
    next: usize,
    settings: Settings,
    period_s: f64,
}

impl OperatorScript {
    /// The script of a validated `cfg` (its errors are [`crate::Config::operator_requests`]').
    pub fn new(cfg: &crate::Config) -> Result<Self, ConfigError> {
        Ok(Self {
            entries: cfg.operator_requests()?,
            next: 0,
            settings: Settings::from_config(cfg),
            period_s: cfg.control_period_s(),
        })
    }

    /// A script with no requests.
    pub fn empty(cfg: &crate::Config) -> Self {
        Self {
            entries: Vec::new(),
            next: 0,
            settings: Settings::from_config(cfg),
            period_s: cfg.control_period_s(),
        }
    }

    /// The settings in force (after the requests played so far).
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// The next request due by plant time `t_s`, applied to the settings; `None` when none is.
    /// Call until `None` at each control step.
    pub fn next_due(&mut self, t_s: f64) -> Option<ScriptStep> {
        let entry = *self
            .entries
            .get(self.next)
            .filter(|e| is_due(e.at_s, t_s))?;
        self.next += 1;
        let outcome = self.settings.apply(&entry.request, self.period_s);
        if let Ok(Some(next)) = &outcome {
            self.settings = *next;
        }
        Some(ScriptStep {
            at_s: entry.at_s,
            request: entry.request,
            outcome,
        })
    }

    /// Whether every request has been played.
    pub fn finished(&self) -> bool {
        self.next == self.entries.len()
    }
}

/// A gain change the configuration checks refused: the key and why.
#[derive(Debug, Clone, PartialEq)]
pub struct GainError {
    pub key: String,
    pub reason: String,
}

impl From<ConfigError> for GainError {
    fn from(e: ConfigError) -> Self {
        match e {
            ConfigError::Invalid {
                key, value, reason, ..
            } => Self {
                key,
                reason: format!("{value}: {reason}"),
            },
            other => Self {
                key: String::new(),
                reason: other.to_string(),
            },
        }
    }
}

/// Why a request was refused. A refused request changes nothing.
#[derive(Debug, Clone, PartialEq)]
pub enum Refusal {
    /// Not a request this grammar knows.
    Syntax,
    UnknownMode,
    UnknownLaw,
    UnknownGain,
    GainCount {
        count: usize,
    },
    /// A gain value out of range (the config's own checks).
    Gain(GainError),
    /// k1/k2 asked of a law without a super-twisting term.
    NoSuperTwisting {
        law: LawKind,
    },
    StationPose,
    WaypointCount {
        count: usize,
    },
    Waypoint {
        index: usize,
        field: &'static str,
    },
    ArrivalRadius,
    RouteFile {
        reason: RouteFileError,
    },
    /// A wire message that no encoder writes (a field out of its range).
    Malformed {
        field: &'static str,
    },
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Syntax => f.write_str(
                "not a request: expected status | mode auto|hold|estop | law NAME | \
                 reference paper | reference station X Y PSI | reference waypoints FILE | \
                 gains KEY=VALUE...",
            ),
            Self::UnknownMode => f.write_str("unknown mode (expected auto, hold or estop)"),
            Self::UnknownLaw => {
                let names: Vec<&str> = LawKind::ALL.iter().map(|l| l.name()).collect();
                write!(f, "unknown law (expected one of {})", names.join(", "))
            }
            Self::UnknownGain => {
                let names: Vec<&str> = GainKey::ALL.iter().map(|k| k.name()).collect();
                write!(
                    f,
                    "unknown gain (expected one of {}; lambda, k1 and k2 take .surge, .sway or \
                     .yaw)",
                    names.join(", ")
                )
            }
            Self::GainCount { count } => {
                write!(f, "{count} gain changes (1 to {MAX_GAIN_CHANGES} allowed)")
            }
            Self::Gain(e) => write!(f, "gain {} = {}", e.key, e.reason),
            Self::NoSuperTwisting { law } => {
                write!(f, "law {law} has no super-twisting gains (k1, k2)")
            }
            Self::StationPose => {
                f.write_str("station pose must be finite, with |x| and |y| at most 1e7 m")
            }
            Self::WaypointCount { count } => {
                write!(f, "{count} waypoints (1 to {MAX_WAYPOINTS} allowed)")
            }
            Self::Waypoint { index, field } => write!(
                f,
                "waypoint {index}: {field} must be finite (|x|, |y| ≤ 1e7 m; speed in \
                 (0, {MAX_LEG_SPEED_M_S}] m/s)"
            ),
            Self::ArrivalRadius => write!(
                f,
                "arrival_radius_m must be in (0, {MAX_ARRIVAL_RADIUS_M}] m"
            ),
            Self::RouteFile { reason } => match reason {
                RouteFileError::Io(kind) => write!(f, "cannot read the waypoint file: {kind}"),
                RouteFileError::TooLarge { bytes } => write!(
                    f,
                    "waypoint file of {bytes} bytes (at most {MAX_ROUTE_FILE_BYTES})"
                ),
                RouteFileError::Parse(e) => write!(f, "invalid waypoint file: {e}"),
            },
            Self::Malformed { field } => write!(f, "malformed request message: {field}"),
        }
    }
}

impl std::error::Error for Refusal {}

/// Which reference is tracked (`ReferenceMsg::kind`, `StatusMsg::reference_kind`) or asked for
/// (`SettingsMsg`, where `Configured` means the configured one).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum ReferenceKind {
    /// The configured reference (settings only: the controller reports what it is).
    Configured = 0,
    /// Eq. 27.
    Paper = 1,
    /// A fixed pose.
    Station = 2,
    /// A waypoint route.
    Route = 3,
    /// The pose where the plant's hold mode was entered.
    Hold = 4,
}

impl ReferenceKind {
    pub const ALL: [Self; 5] = [
        Self::Configured,
        Self::Paper,
        Self::Station,
        Self::Route,
        Self::Hold,
    ];

    pub fn from_u32(v: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|k| *k as u32 == v)
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Configured => "configured",
            Self::Paper => "paper",
            Self::Station => "station",
            Self::Route => "route",
            Self::Hold => "hold",
        }
    }
}

/// What a request asks: the `kind` of its wire message (`OperatorRequestMsg`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum RequestKind {
    Status = 0,
    Mode = 1,
    Law = 2,
    ReferencePaper = 3,
    ReferenceStation = 4,
    ReferenceRoute = 5,
    Gains = 6,
}

impl RequestKind {
    pub const ALL: [Self; 7] = [
        Self::Status,
        Self::Mode,
        Self::Law,
        Self::ReferencePaper,
        Self::ReferenceStation,
        Self::ReferenceRoute,
        Self::Gains,
    ];

    pub fn from_u32(v: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|k| *k as u32 == v)
    }

    /// The kind of `request`.
    pub fn of(request: &Request) -> Self {
        match request {
            Request::Status => Self::Status,
            Request::Mode(_) => Self::Mode,
            Request::Law(_) => Self::Law,
            Request::Reference(ReferenceRequest::Paper) => Self::ReferencePaper,
            Request::Reference(ReferenceRequest::Station { .. }) => Self::ReferenceStation,
            Request::Reference(ReferenceRequest::Route(_)) => Self::ReferenceRoute,
            Request::Gains(_) => Self::Gains,
        }
    }
}

impl ReferenceKind {
    /// The kind of a requested reference (`None`: the configured one).
    pub fn of(r: Option<&ReferenceRequest>) -> Self {
        match r {
            None => Self::Configured,
            Some(ReferenceRequest::Paper) => Self::Paper,
            Some(ReferenceRequest::Station { .. }) => Self::Station,
            Some(ReferenceRequest::Route(_)) => Self::Route,
        }
    }

    /// The kind a configured reference is.
    pub fn of_config(r: &ReferenceConfig) -> Self {
        match r {
            ReferenceConfig::Paper { .. } => Self::Paper,
            ReferenceConfig::StationKeeping { .. } => Self::Station,
        }
    }
}

#[cfg(test)]
mod tests;
