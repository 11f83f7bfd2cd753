//! The configuration schema: one TOML file read by every process and by `asv sim`.
//!
//! Parsing is strict (an unknown key is an error) and [`Config::validate`] checks every value
//! once at start-up; each error names the offending key. Every key has a default, and the
//! defaults are the paper scenario (SPEC §4), so a file only needs what it changes.

use std::f64::consts::PI;
use std::fmt;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::model::{ModelPreset, Vec3, VesselModel, VesselParams};
use crate::operator::{Refusal, Request, ScriptedRequest, Settings};
use crate::reference::{PaperTrajectory, Reference, StationKeeping};

/// The paper scenario as shipped (`configs/paper.toml`): the default, [`Config::paper`], written
/// out (a test checks that it parses to it).
pub const PAPER_TOML: &str = include_str!("../../../configs/paper.toml");

/// CPU numbers must be below this (the size of the kernel's CPU set).
pub const MAX_CPUS: usize = 1024;

/// An inclusive range a configured number must lie in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limit {
    pub min: f64,
    pub max: f64,
}

impl Limit {
    pub const fn new(min: f64, max: f64) -> Self {
        Self { min, max }
    }
}

/// The bounds [`Config::validate`] enforces on every rate, interval and duration, and on the
/// combinations that size buffers or start-up work. Each is named in its error and documented
/// beside its key in `configs/paper.toml`.
pub mod limits {
    use super::Limit;

    /// `duration_s` (s); also at least one control period. Exactly 0 means "until stopped".
    pub const DURATION_S: Limit = Limit::new(1e-3, 1e9);
    /// `rates.control_hz` (Hz).
    pub const CONTROL_HZ: Limit = Limit::new(1.0, 10_000.0);
    /// `rates.physics_hz` (Hz); also a whole multiple of the control rate.
    pub const PHYSICS_HZ: Limit = Limit::new(1.0, 100_000.0);
    /// `reference.period_s` (s).
    pub const REFERENCE_PERIOD_S: Limit = Limit::new(0.1, 1e7);
    /// `controller.t_d_s` (s); also at least one control period.
    pub const T_D_S: Limit = Limit::new(1e-4, 3600.0);
    /// `controller.lmpc.horizon_s` (s); also at least one control period.
    pub const LMPC_HORIZON_S: Limit = Limit::new(1e-4, 600.0);
    /// Steps of the lmpc horizon (`horizon_s × control_hz`): the Riccati recursion at start-up.
    pub const LMPC_HORIZON_STEPS: f64 = 100_000.0;
    /// `plant.disturbance.current_m_s`: the water's speed (m/s).
    pub const CURRENT_SPEED_M_S: Limit = Limit::new(0.0, 5.0);
    /// `plant.disturbance.wind_std`: the steady standard deviation of each force (N, N, N·m).
    pub const WIND_STD: Limit = Limit::new(0.0, 1e6);
    /// `plant.disturbance.wind_time_constant_s` (s).
    pub const WIND_TIME_CONSTANT_S: Limit = Limit::new(0.1, 1e6);
    /// `runtime.watchdog_s` (s); at least two control periods are used whatever is configured.
    pub const WATCHDOG_S: Limit = Limit::new(1e-4, 10.0);
    /// `runtime.silence_timeout_s` (s); at least two control periods are used.
    pub const SILENCE_TIMEOUT_S: Limit = Limit::new(1e-4, 10.0);
    /// `runtime.heartbeat_timeout_s` (s); at least four control periods are used.
    pub const HEARTBEAT_TIMEOUT_S: Limit = Limit::new(0.5, 3600.0);
    /// `runtime.stats_interval_s` (s).
    pub const STATS_INTERVAL_S: Limit = Limit::new(0.01, 60.0);
    /// Ticks in one loop-statistics window (`stats_interval_s × control_hz`): the size of the
    /// daemons' timing buffer.
    pub const STATS_WINDOW_TICKS: f64 = 100_000.0;
    /// `recorder.chunk_interval_s` (s): a killed recorder loses at most about this much.
    pub const CHUNK_INTERVAL_S: Limit = Limit::new(0.01, 1.0);
    /// `recorder.min_free_mb` (MiB, 0 = no floor): free space the recorder keeps on its disk.
    pub const MIN_FREE_MB: Limit = Limit::new(0.0, 1e6);
    /// `recorder.max_file_mb` (MiB) when not 0 (off): the size at which a log is split.
    pub const MAX_FILE_MB: Limit = Limit::new(1.0, 1e6);
    /// `recorder.max_file_s` (s) when not 0 (off): the age at which a log is split.
    pub const MAX_FILE_S: Limit = Limit::new(1.0, 604_800.0);
    /// `recorder.keep_total_mb` (MiB) when not 0 (off): the budget of a recorder's logs.
    pub const KEEP_TOTAL_MB: Limit = Limit::new(1.0, 1e9);
    /// `controller.cmpc.horizon_s` (s); also at least one control period.
    pub const CMPC_HORIZON_S: Limit = Limit::new(1e-4, 60.0);
    /// Blocks of the cmpc horizon (`horizon_s / block_s`, rounded up): the QP has three
    /// variables per block, so this bounds its size and the solve time.
    pub const CMPC_BLOCKS: f64 = 50.0;
    /// Steps of the cmpc horizon (`horizon_s × control_hz`): the condensing at start-up.
    pub const CMPC_HORIZON_STEPS: f64 = 100_000.0;
    /// `controller.cmpc.max_iter`: interior-point iterations per solve.
    pub const CMPC_MAX_ITER: Limit = Limit::new(1.0, 1000.0);
    /// `controller.cmpc.tolerance`: the solver's gap and feasibility tolerances.
    pub const CMPC_TOLERANCE: Limit = Limit::new(1e-12, 1e-2);
    /// `controller.cmpc.mp_stsmc_qp_heading_weight`: relative to the inertia metric's own.
    pub const QP_HEADING_WEIGHT: Limit = Limit::new(1e-6, 1e6);
    /// `controller.cmpc.time_budget_s` (s); also below one control period.
    pub const CMPC_TIME_BUDGET_S: Limit = Limit::new(1e-5, 1.0);
    /// `[[operator]]` `at_s` (s).
    pub const OPERATOR_AT_S: Limit = Limit::new(0.0, 1e9);
    /// Most `[[operator]]` entries in one config.
    pub const OPERATOR_ENTRIES: usize = 1024;
    /// `gateway.max_rate_hz` (Hz): the live view's rate per channel and client.
    pub const GATEWAY_MAX_RATE_HZ: Limit = Limit::new(0.1, 1000.0);
    /// `gateway.rate_limit_per_s`: HTTP requests per second and client address.
    pub const GATEWAY_RATE_LIMIT_PER_S: Limit = Limit::new(0.1, 100_000.0);
    /// `gateway.rate_limit_burst`: requests a client may send at once before the rate applies.
    pub const GATEWAY_RATE_LIMIT_BURST: Limit = Limit::new(1.0, 100_000.0);
    /// `gateway.nice`: the gateway never runs above normal priority (0), at most 19.
    pub const GATEWAY_NICE: Limit = Limit::new(0.0, 19.0);
    /// `shore.state_hz`, `shore.status_hz`, `shore.stats_hz` (Hz): telemetry to the shore.
    pub const SHORE_RATE_HZ: Limit = Limit::new(0.01, 100.0);
    /// `shore.event_queue`: events kept for a shore that is not listening (oldest dropped).
    pub const SHORE_EVENT_QUEUE: Limit = Limit::new(1.0, 1_000_000.0);
    /// Most endpoints in `shore.listen` plus `shore.connect`.
    pub const SHORE_ENDPOINTS: usize = 64;
}

/// The four control laws of SPEC §3 and the two constrained (QP) laws of
/// `docs/constrained-mpc.md`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LawKind {
    SmMpc,
    Stsmc,
    MpStsmc,
    Lmpc,
    Cmpc,
    MpStsmcQp,
}

impl LawKind {
    /// Every law, in the order reports list them.
    pub const ALL: [LawKind; 6] = [
        LawKind::MpStsmc,
        LawKind::SmMpc,
        LawKind::Stsmc,
        LawKind::Lmpc,
        LawKind::Cmpc,
        LawKind::MpStsmcQp,
    ];

    /// The name used in configs, on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::SmMpc => "sm-mpc",
            Self::Stsmc => "stsmc",
            Self::MpStsmc => "mp-stsmc",
            Self::Lmpc => "lmpc",
            Self::Cmpc => "cmpc",
            Self::MpStsmcQp => "mp-stsmc-qp",
        }
    }

    /// The numeric id carried in command messages.
    pub fn id(self) -> u32 {
        match self {
            Self::SmMpc => 1,
            Self::Stsmc => 2,
            Self::MpStsmc => 3,
            Self::Lmpc => 4,
            Self::Cmpc => 5,
            Self::MpStsmcQp => 6,
        }
    }

    /// The law with a numeric id, if any.
    pub fn from_id(id: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|l| l.id() == id)
    }
}

impl fmt::Display for LawKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for LawKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|l| l.name() == s)
            .ok_or_else(|| {
                format!(
                    "unknown controller '{s}' (expected one of sm-mpc, stsmc, mp-stsmc, lmpc, \
                     cmpc, mp-stsmc-qp)"
                )
            })
    }
}

/// One sensor channel of `[sensors]` (docs/estimation.md): each component measured as
/// `truth + bias + N(0, std²)`, sampled on the plant ticks at `rate_hz` and held in between.
/// `std` and `bias` have one entry per component of the channel: `[x m, y m]` for `position`,
/// `[psi rad]` for `heading`, `[u m/s, v m/s, r rad/s]` for `velocity`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorChannel<A> {
    /// Standard deviation of the white noise per component (≥ 0).
    pub std: A,
    /// Constant bias per component.
    pub bias: A,
    /// Sample rate (Hz): above 0, at most the plant's tick rate (`rates.control_hz`); absent:
    /// every tick.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rate_hz: Option<f64>,
}

impl<A: AsRef<[f64]>> SensorChannel<A> {
    /// The sample rate in use (Hz): the configured one, or every tick of `tick_hz`.
    pub fn rate_hz(&self, tick_hz: f64) -> f64 {
        self.rate_hz.unwrap_or(tick_hz)
    }

    fn validate(&self, key: &str, tick_hz: f64) -> Result<(), ConfigError> {
        for (i, &x) in self.std.as_ref().iter().enumerate() {
            non_negative(&format!("{key}.std[{i}]"), x)?;
        }
        for (i, &x) in self.bias.as_ref().iter().enumerate() {
            finite(&format!("{key}.bias[{i}]"), x)?;
        }
        if let Some(rate) = self.rate_hz {
            let rate_key = format!("{key}.rate_hz");
            positive(&rate_key, rate)?;
            if rate > tick_hz * (1.0 + 1e-9) {
                return Err(invalid(
                    rate_key,
                    rate,
                    &format!(
                        "must not exceed the plant's tick rate rates.control_hz = {tick_hz} Hz"
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// `[sensors]`: what the plant measures (docs/estimation.md). Off by default: the measurements
/// in `VesselState` are then the truth, all fresh every tick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorsConfig {
    pub enabled: bool,
    /// Seed of the noise generator: one seed, one run (reproducible).
    pub seed: u64,
    /// Earth-fixed position `[x, y]` (a GNSS receiver).
    pub position: SensorChannel<[f64; 2]>,
    /// Heading `psi` (a compass; continuous, like the plant's ψ).
    pub heading: SensorChannel<[f64; 1]>,
    /// Body velocity `[u, v, r]` (a DVL or GNSS velocity, and a rate gyro).
    pub velocity: SensorChannel<[f64; 3]>,
}

impl Default for SensorsConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            seed: 1,
            position: SensorChannel::default(),
            heading: SensorChannel::default(),
            velocity: SensorChannel::default(),
        }
    }
}

impl SensorsConfig {
    /// Checks every channel against the plant's tick rate `tick_hz`.
    pub fn validate(&self, tick_hz: f64) -> Result<(), ConfigError> {
        self.position.validate("sensors.position", tick_hz)?;
        self.heading.validate("sensors.heading", tick_hz)?;
        self.velocity.validate("sensors.velocity", tick_hz)
    }

    /// The noise standard deviation of the six measured components `[x, y, psi, u, v, r]`.
    pub fn std6(&self) -> [f64; 6] {
        let (p, h, v) = (&self.position.std, &self.heading.std, &self.velocity.std);
        [p[0], p[1], h[0], v[0], v[1], v[2]]
    }
}

/// `[estimator]`: the controller's Kalman filter on `[η, ν]` (docs/estimation.md). Off by
/// default: the controller acts on the measurements (the truth when `[sensors]` is off).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorConfig {
    pub enabled: bool,
    /// Process noise: standard deviation of the unmodelled body acceleration (disturbance and
    /// model error) `[u̇ m/s², v̇ m/s², ṙ rad/s²]`, white over each prediction step.
    pub accel_std: [f64; 3],
    /// Measurement noise assumed per component `[x m, y m, psi rad, u m/s, v m/s, r rad/s]`;
    /// absent: the `[sensors]` standard deviations. Each is used at least
    /// [`EstimatorConfig::MIN_MEASUREMENT_STD`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub measurement_std: Option<[f64; 6]>,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            accel_std: [0.05, 0.05, 0.05],
            measurement_std: None,
        }
    }
}

impl EstimatorConfig {
    /// The smallest measurement standard deviation used (a noise-free sensor is trusted this
    /// much, which keeps the innovation covariance invertible).
    pub const MIN_MEASUREMENT_STD: f64 = 1e-6;

    /// Checks the section.
    pub fn validate(&self) -> Result<(), ConfigError> {
        each("estimator.accel_std", &self.accel_std, non_negative)?;
        if let Some(m) = &self.measurement_std {
            for (i, &x) in m.iter().enumerate() {
                non_negative(&format!("estimator.measurement_std[{i}]"), x)?;
            }
        }
        Ok(())
    }

    /// The measurement standard deviations in use for `sensors`, each at least
    /// [`Self::MIN_MEASUREMENT_STD`].
    pub fn measurement_std(&self, sensors: &SensorsConfig) -> [f64; 6] {
        let std = self.measurement_std.unwrap_or_else(|| sensors.std6());
        std.map(|x| x.max(Self::MIN_MEASUREMENT_STD))
    }
}

/// A complete run configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Scenario name shown in reports.
    pub name: String,
    /// Length of a run (s).
    pub duration_s: f64,
    pub rates: Rates,
    pub reference: ReferenceConfig,
    pub plant: PlantConfig,
    pub actuator: ActuatorConfig,
    /// The thrusters the generalized force is allocated to (`ideal`: none, τ as it is).
    pub allocation: crate::thrusters::AllocationConfig,
    pub controller: ControllerConfig,
    pub runtime: RuntimeConfig,
    pub recorder: RecorderConfig,
    pub gateway: GatewayConfig,
    pub shore: ShoreConfig,
    /// The plant's simulated sensors (off: the measurements are the truth).
    pub sensors: SensorsConfig,
    /// The controller's state estimator (off: it controls on the measurements).
    pub estimator: EstimatorConfig,
    /// Scripted operator requests, in order of `at_s` (`[[operator]]` tables).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub operator: Vec<OperatorEntry>,
}

/// One scripted operator request: applied at the first control step whose plant time is at
/// least `at_s`, exactly as the same request from `asv ctl` would be.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OperatorEntry {
    /// Plant time (s).
    pub at_s: f64,
    /// The request in the `asv ctl` grammar ([`Request::parse`]), e.g. `"law stsmc"`,
    /// `"mode hold"`, `"gains k1.yaw=0.5"`, `"reference waypoints configs/routes/square.toml"`
    /// (a waypoint file is read, relative to the working directory, when the config is loaded).
    pub request: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Rates {
    /// Physics (RK4) rate (Hz); a whole multiple of the control rate.
    pub physics_hz: f64,
    /// Control loop rate (Hz): the plant's tick and the controller's period.
    pub control_hz: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, tag = "kind", rename_all = "kebab-case")]
pub enum ReferenceConfig {
    /// Eq. 27.
    Paper {
        #[serde(default = "default_x_d")]
        x_d_m: f64,
        #[serde(default = "default_y_amp")]
        y_amplitude_m: f64,
        #[serde(default = "default_psi_amp")]
        psi_amplitude_rad: f64,
        #[serde(default = "default_period")]
        period_s: f64,
    },
    /// Hold a fixed pose `[x m, y m, psi rad]`.
    StationKeeping { eta_d: [f64; 3] },
}

fn default_x_d() -> f64 {
    0.5
}
fn default_y_amp() -> f64 {
    0.1
}
fn default_psi_amp() -> f64 {
    PI
}
fn default_period() -> f64 {
    40.0
}

/// A vessel parameter set: a preset, optionally scaled, optionally with its inertia overridden.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    pub preset: ModelPreset,
    /// Factor on every entry of M.
    pub inertia_scale: f64,
    /// Factor on every damping coefficient.
    pub damping_scale: f64,
    /// Explicit inertia entries (kg, kg, kg·m, kg·m²), replacing the preset's before scaling.
    pub m11: Option<f64>,
    pub m22: Option<f64>,
    pub m23: Option<f64>,
    pub m33: Option<f64>,
    /// Explicit damping coefficients `[a0, a1, a2]` (eq. 26: `d11 = a0 + a1|u| + a2 u²`, the
    /// others `a0 + a1|v| + a2|r|`), replacing the preset's before scaling.
    pub d11: Option<[f64; 3]>,
    pub d22: Option<[f64; 3]>,
    pub d23: Option<[f64; 3]>,
    pub d32: Option<[f64; 3]>,
    pub d33: Option<[f64; 3]>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantConfig {
    /// The simulated vessel.
    pub model: ModelConfig,
    /// Scale of the disturbance Γ of eq. 3 (1 = paper, 0 = none); `disturbance.kind = "paper"`
    /// only.
    pub disturbance_scale: f64,
    /// The sea the vessel sails in: the paper's eq. 3, or a current and a wind.
    pub disturbance: DisturbanceConfig,
    /// Initial pose `[x m, y m, psi rad]`.
    pub initial_eta: [f64; 3],
    /// Initial body velocity `[u m/s, v m/s, r rad/s]`.
    pub initial_nu: [f64; 3],
    /// Divergence bound on |ν| (Euclidean norm of `[u, v, r]`).
    pub max_speed: f64,
}

/// `[plant.disturbance]`: the environment's disturbance Γ (docs/model.md, "Disturbances").
/// One table with a `kind` (not a tagged enum, so that each bad value's error names its key);
/// the keys of `current-wind` are refused beside `kind = "paper"`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DisturbanceConfig {
    pub kind: DisturbanceKind,
    /// `current-wind`: the water's earth-frame velocity `[north m/s, east m/s]` (default still).
    pub current_m_s: Option<[f64; 2]>,
    /// `current-wind`: steady standard deviation of the force `[north N, east N, yaw N·m]`
    /// (default none).
    pub wind_std: Option<[f64; 3]>,
    /// `current-wind`: correlation time T of the force (s), `ḃ = −b/T + w` (default 20 s).
    pub wind_time_constant_s: Option<f64>,
    /// `current-wind`: the force's random sequence; one seed, one sea (default 0).
    pub seed: Option<u64>,
}

/// Which disturbance (`plant.disturbance.kind`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DisturbanceKind {
    /// Eq. 3 (SPEC §1), scaled by `plant.disturbance_scale`: the paper's scenario.
    #[default]
    Paper,
    /// A constant, irrotational current in the equations of relative motion, and a slowly
    /// varying earth-frame force, first-order Gauss–Markov per axis (Fossen's models of a
    /// current and of wind and wave drift), seeded.
    CurrentWind,
}

/// A current and a wind, defaults filled in (see [`DisturbanceConfig`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurrentWindConfig {
    pub current_m_s: [f64; 2],
    pub wind_std: [f64; 3],
    pub wind_time_constant_s: f64,
    pub seed: u64,
}

impl DisturbanceConfig {
    /// The current and wind of a `current-wind` disturbance (`None` for `paper`).
    pub fn current_wind(&self) -> Option<CurrentWindConfig> {
        (self.kind == DisturbanceKind::CurrentWind).then(|| CurrentWindConfig {
            current_m_s: self.current_m_s.unwrap_or([0.0; 2]),
            wind_std: self.wind_std.unwrap_or([0.0; 3]),
            wind_time_constant_s: self.wind_time_constant_s.unwrap_or(20.0),
            seed: self.seed.unwrap_or(0),
        })
    }

    fn validate(&self, scale: f64, max_speed: f64) -> Result<(), ConfigError> {
        let Some(CurrentWindConfig {
            current_m_s,
            wind_std,
            wind_time_constant_s,
            seed: _,
        }) = self.current_wind()
        else {
            let set = [
                ("current_m_s", self.current_m_s.is_some()),
                ("wind_std", self.wind_std.is_some()),
                ("wind_time_constant_s", self.wind_time_constant_s.is_some()),
                ("seed", self.seed.is_some()),
            ];
            return match set.into_iter().find(|(_, on)| *on) {
                Some((key, _)) => Err(invalid(
                    format!("plant.disturbance.{key}"),
                    "(set)",
                    "belongs to kind = \"current-wind\", not to kind = \"paper\"",
                )),
                None => Ok(()),
            };
        };
        if scale != 1.0 {
            return Err(invalid(
                "plant.disturbance_scale",
                scale,
                "scales eq. 3 only; with plant.disturbance.kind = \"current-wind\" leave it out \
                 (set the current and wind_std instead)",
            ));
        }
        let key = "plant.disturbance.current_m_s";
        each(key, &current_m_s, finite)?;
        let speed = current_m_s[0].hypot(current_m_s[1]);
        within(key, speed, limits::CURRENT_SPEED_M_S)?;
        if speed >= max_speed {
            return Err(invalid(
                key,
                speed,
                &format!("the current is as fast as plant.max_speed = {max_speed}"),
            ));
        }
        for (i, s) in wind_std.into_iter().enumerate() {
            within(
                &format!("plant.disturbance.wind_std[{i}]"),
                s,
                limits::WIND_STD,
            )?;
        }
        within(
            "plant.disturbance.wind_time_constant_s",
            wind_time_constant_s,
            limits::WIND_TIME_CONSTANT_S,
        )?;
        Ok(())
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActuatorConfig {
    /// Symmetric thrust limits `[surge N, sway N, yaw N·m]`; absent = unlimited. The controller
    /// clips to them and the plant's actuators saturate at them.
    pub thrust_limit: Option<[f64; 3]>,
    /// Symmetric thrust-rate limits `[surge N/s, sway N/s, yaw N·m/s]`; absent = unlimited.
    /// Constraints of the QP laws (`cmpc`, `mp-stsmc-qp`, and their fallback); the other laws
    /// and the plant do not use them.
    pub rate_limit: Option<[f64; 3]>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    pub law: LawKind,
    /// The controller's nominal model (M̂, Ĉ, D̂).
    pub nominal: ModelConfig,
    /// Sliding-surface gain λ per axis (1/s).
    pub lambda: [f64; 3],
    /// MPC prediction horizon t_d (s); k_mp = 3 / (2 t_d).
    pub t_d_s: f64,
    /// Wrap the heading error continuously (off: the reference is continuous).
    pub wrap_heading: bool,
    pub stsmc: SuperTwistingGains,
    pub mp_stsmc: SuperTwistingGains,
    pub lmpc: LmpcConfig,
    pub cmpc: CmpcConfig,
}

/// The constrained MPC (`cmpc`) and the QP solves of both QP laws (`docs/constrained-mpc.md`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CmpcConfig {
    /// Prediction horizon (s), discretised at the control period.
    pub horizon_s: f64,
    /// Move blocking: the acceleration is held over blocks of this length (s), rounded to whole
    /// control periods; three QP variables per block.
    pub block_s: f64,
    /// Position error weight.
    pub q: f64,
    /// Velocity error weight.
    pub qd: f64,
    /// Acceleration weight.
    pub r_w: f64,
    /// End the horizon in the infinite-horizon cost-to-go of the unblocked double integrator
    /// with these weights (the discrete Riccati solution) instead of one more stage cost.
    pub terminal_cost: bool,
    /// Relative weight of each axis's cost `[x, y, ψ]` (q, qd and r_w of the axis together):
    /// leaves each axis's unconstrained optimum alone and sets what the QP gives up on which
    /// axis when the limits couple them (metres against radians).
    pub axis_weight: [f64; 3],
    /// `mp-stsmc-qp`: the weight of the heading acceleration in its metric, the nominal
    /// inertia's `δτᵀ M̂⁻¹ δτ` (1: that metric; below 1 the QP gives up heading first, above 1
    /// position).
    pub mp_stsmc_qp_heading_weight: f64,
    /// Interior-point iterations per solve; past them the step falls back.
    pub max_iter: u32,
    /// Wall time per solve (s); past it the step falls back. At most half the control period
    /// is used.
    pub time_budget_s: f64,
    /// Solver tolerance on the duality gap (absolute and relative) and on feasibility.
    pub tolerance: f64,
}

/// Super-twisting gains per axis, in acceleration units (SPEC §3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SuperTwistingGains {
    pub k1: [f64; 3],
    pub k2: [f64; 3],
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LmpcConfig {
    pub q: f64,
    pub qd: f64,
    pub r_w: f64,
    pub horizon_s: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RuntimeConfig {
    /// Prefix of every IPC service name; distinct instances never see each other.
    pub instance: String,
    /// Plant waits for each command before advancing (deterministic, as fast as possible).
    pub lockstep: bool,
    /// With no fresh command for this long the plant enters the safe state (s).
    pub watchdog_s: f64,
    /// The controller reports the plant silent after this long without a state (s).
    pub silence_timeout_s: f64,
    /// A daemon whose loop sends no heartbeat for this long is killed and restarted by its
    /// supervisor (`asv run`; systemd's `WatchdogSec=` in the units) (s).
    pub heartbeat_timeout_s: f64,
    /// Loop statistics are published about this often (s).
    pub stats_interval_s: f64,
    /// The plant sleeps to this margin before each deadline and spins the rest (µs, 0 = off).
    pub spin_margin_us: u64,
    /// Lock all memory (mlockall) at start-up.
    pub mlockall: bool,
    /// SCHED_FIFO priority of the plant's and the controller's loop threads in real time
    /// (1–99; 0 = normal scheduling). Where the host does not permit it the daemons warn and
    /// run at normal scheduling; lockstep always runs at normal scheduling.
    pub sched_fifo_priority: i32,
    /// CPUs the daemons are pinned to (empty = no pinning).
    pub cpu_affinity: Vec<usize>,
    /// Hold this PM QoS limit on CPU wake-up latency (µs) through /dev/cpu_dma_latency while
    /// running, keeping idle CPUs out of deep sleep states (0 = shallowest; absent = leave alone).
    pub cpu_dma_latency_us: Option<u32>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecorderConfig {
    /// Directory for MCAP logs.
    pub out_dir: String,
    /// A chunk is closed at least this often, bounding loss on a crash (s).
    pub chunk_interval_s: f64,
    /// Free space (MiB) the recorder leaves on its disk: below it, it refuses to start, and
    /// while recording it finishes the file and waits for space (0 = no floor).
    pub min_free_mb: f64,
    /// Split the log when the file reaches this size (MiB; 0 = never).
    pub max_file_mb: f64,
    /// Split the log when the file is this old (s; 0 = never).
    pub max_file_s: f64,
    /// Delete this recorder's oldest finished logs while all of them together exceed this
    /// (MiB; 0 = keep everything).
    pub keep_total_mb: f64,
    /// fdatasync the file after each chunk (off a helper thread), bounding what a power loss
    /// costs to about one chunk interval.
    pub sync_chunks: bool,
}

/// The network gateway (`asv-gateway`): its addresses, live-view rate, token and rate limit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GatewayConfig {
    /// HTTP API and metrics (`host:port`; port 0 picks a free port).
    pub listen: String,
    /// Foxglove WebSocket live view (`host:port`; port 0 picks a free port).
    pub foxglove_listen: String,
    /// Most messages per second per live-view channel (decimated above).
    pub max_rate_hz: f64,
    /// File holding the bearer token for commands (must not be group/other-readable);
    /// `ASV_GATEWAY_TOKEN` is used when absent.
    pub token_file: Option<String>,
    /// Sustained HTTP requests per second per client address.
    pub rate_limit_per_s: f64,
    /// Requests a client may send at once before the rate applies.
    pub rate_limit_burst: u32,
    /// Nice value of the gateway's threads (0–19): under a network load it yields the CPUs
    /// to the loop's daemons.
    pub nice: i32,
}

impl Default for GatewayConfig {
    fn default() -> Self {
        Self {
            listen: "127.0.0.1:7070".into(),
            foxglove_listen: "127.0.0.1:8765".into(),
            max_rate_hz: 20.0,
            token_file: None,
            rate_limit_per_s: 50.0,
            rate_limit_burst: 100,
            nice: 10,
        }
    }
}

impl GatewayConfig {
    /// Checks the section; the error names the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (key, addr) in [
            ("gateway.listen", &self.listen),
            ("gateway.foxglove_listen", &self.foxglove_listen),
        ] {
            if addr.parse::<std::net::SocketAddr>().is_err() {
                return Err(invalid(
                    key,
                    format!("{addr:?}"),
                    "must be an IP address and port, e.g. 127.0.0.1:7070",
                ));
            }
        }
        within(
            "gateway.max_rate_hz",
            self.max_rate_hz,
            limits::GATEWAY_MAX_RATE_HZ,
        )?;
        within(
            "gateway.rate_limit_per_s",
            self.rate_limit_per_s,
            limits::GATEWAY_RATE_LIMIT_PER_S,
        )?;
        within(
            "gateway.rate_limit_burst",
            f64::from(self.rate_limit_burst),
            limits::GATEWAY_RATE_LIMIT_BURST,
        )?;
        within("gateway.nice", f64::from(self.nice), limits::GATEWAY_NICE)?;
        if self.token_file.as_deref() == Some("") {
            return Err(invalid("gateway.token_file", "\"\"", "must not be empty"));
        }
        Ok(())
    }
}

/// The shore link over Zenoh (`asv-bridge`): its endpoints, name and telemetry rates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShoreConfig {
    /// Zenoh endpoints to listen on, e.g. `tcp/0.0.0.0:7447` (empty: listen nowhere).
    pub listen: Vec<String>,
    /// Zenoh endpoints to dial, e.g. a shore router `tcp/10.0.0.1:7447`.
    pub connect: Vec<String>,
    /// The vessel's name in the key space `asv/<instance>/...`; `runtime.instance` when absent.
    pub instance: Option<String>,
    /// Vessel states per second to the shore (decimated from the control rate).
    pub state_hz: f64,
    /// Statuses per second to the shore.
    pub status_hz: f64,
    /// Loop statistics per second to the shore.
    pub stats_hz: f64,
    /// Events kept while no shore listens (oldest dropped and counted beyond).
    pub event_queue: u32,
}

impl Default for ShoreConfig {
    fn default() -> Self {
        Self {
            listen: Vec::new(),
            connect: Vec::new(),
            instance: None,
            state_hz: 10.0,
            status_hz: 2.0,
            stats_hz: 1.0,
            event_queue: 1024,
        }
    }
}

/// Whether `name` can be one chunk of a Zenoh key: not empty, no `/`, no wildcard or selector
/// characters (`*`, `$`, `?`, `#`), no whitespace.
pub fn is_key_chunk(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 64
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
}

impl ShoreConfig {
    /// Checks the section; the error names the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.listen.len() + self.connect.len() > limits::SHORE_ENDPOINTS {
            return Err(invalid(
                "shore.listen",
                self.listen.len() + self.connect.len(),
                &format!(
                    "at most {} endpoints in listen and connect together",
                    limits::SHORE_ENDPOINTS
                ),
            ));
        }
        for (key, list) in [
            ("shore.listen", &self.listen),
            ("shore.connect", &self.connect),
        ] {
            for e in list {
                let ok = e.split_once('/').is_some_and(|(proto, addr)| {
                    matches!(proto, "tcp" | "udp") && !addr.is_empty()
                });
                if !ok {
                    return Err(invalid(
                        key,
                        format!("{e:?}"),
                        "must be a Zenoh endpoint tcp/HOST:PORT or udp/HOST:PORT",
                    ));
                }
            }
        }
        if let Some(name) = &self.instance
            && !is_key_chunk(name)
        {
            return Err(invalid(
                "shore.instance",
                format!("{name:?}"),
                "must be 1-64 characters of A-Z a-z 0-9 - _ .",
            ));
        }
        for (key, hz) in [
            ("shore.state_hz", self.state_hz),
            ("shore.status_hz", self.status_hz),
            ("shore.stats_hz", self.stats_hz),
        ] {
            within(key, hz, limits::SHORE_RATE_HZ)?;
        }
        within(
            "shore.event_queue",
            f64::from(self.event_queue),
            limits::SHORE_EVENT_QUEUE,
        )?;
        Ok(())
    }
}

impl Default for Config {
    fn default() -> Self {
        Self {
            name: "paper".into(),
            duration_s: 40.0,
            rates: Rates::default(),
            reference: ReferenceConfig::default(),
            plant: PlantConfig::default(),
            actuator: ActuatorConfig::default(),
            controller: ControllerConfig::default(),
            runtime: RuntimeConfig::default(),
            recorder: RecorderConfig::default(),
            operator: Vec::new(),
            gateway: GatewayConfig::default(),
            shore: ShoreConfig::default(),
            sensors: SensorsConfig::default(),
            estimator: EstimatorConfig::default(),
            allocation: crate::thrusters::AllocationConfig::default(),
        }
    }
}

impl Default for Rates {
    fn default() -> Self {
        Self {
            physics_hz: 1000.0,
            control_hz: 100.0,
        }
    }
}

impl Default for ReferenceConfig {
    fn default() -> Self {
        Self::paper()
    }
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self {
            preset: ModelPreset::Paper,
            inertia_scale: 1.0,
            damping_scale: 1.0,
            m11: None,
            m22: None,
            m23: None,
            m33: None,
            d11: None,
            d22: None,
            d23: None,
            d32: None,
            d33: None,
        }
    }
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            model: ModelConfig::default(),
            disturbance_scale: 1.0,
            disturbance: DisturbanceConfig::default(),
            initial_eta: [0.0; 3],
            initial_nu: [0.0; 3],
            max_speed: 20.0,
        }
    }
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            law: LawKind::MpStsmc,
            nominal: ModelConfig::default(),
            lambda: [1.0; 3],
            t_d_s: 2.0,
            wrap_heading: false,
            stsmc: SuperTwistingGains {
                k1: [1.0; 3],
                k2: [0.2; 3],
            },
            mp_stsmc: SuperTwistingGains {
                k1: [0.35; 3],
                k2: [0.07; 3],
            },
            lmpc: LmpcConfig::default(),
            cmpc: CmpcConfig::default(),
        }
    }
}

impl Default for CmpcConfig {
    fn default() -> Self {
        Self {
            horizon_s: 1.0,
            block_s: 0.2,
            q: 1.0,
            qd: 0.0,
            r_w: 0.25,
            terminal_cost: true,
            axis_weight: [1.0, 1.0, 0.001],
            mp_stsmc_qp_heading_weight: 1.25,
            max_iter: 50,
            time_budget_s: 0.004,
            tolerance: 1e-7,
        }
    }
}

impl Default for LmpcConfig {
    fn default() -> Self {
        Self {
            q: 1.0,
            qd: 0.0,
            r_w: 0.25,
            horizon_s: 1.0,
        }
    }
}

impl Default for RuntimeConfig {
    fn default() -> Self {
        Self {
            instance: "asv".into(),
            lockstep: false,
            watchdog_s: 0.1,
            silence_timeout_s: 0.05,
            heartbeat_timeout_s: 3.0,
            stats_interval_s: 1.0,
            spin_margin_us: 0,
            mlockall: false,
            sched_fifo_priority: 80,
            cpu_affinity: Vec::new(),
            cpu_dma_latency_us: None,
        }
    }
}

impl RecorderConfig {
    /// Checks the storage keys (free-space floor, split sizes, retention); errors name the key.
    fn validate_storage(&self) -> Result<(), ConfigError> {
        within(
            "recorder.min_free_mb",
            self.min_free_mb,
            limits::MIN_FREE_MB,
        )?;
        for (key, x, limit) in [
            (
                "recorder.max_file_mb",
                self.max_file_mb,
                limits::MAX_FILE_MB,
            ),
            ("recorder.max_file_s", self.max_file_s, limits::MAX_FILE_S),
            (
                "recorder.keep_total_mb",
                self.keep_total_mb,
                limits::KEEP_TOTAL_MB,
            ),
        ] {
            if x != 0.0 {
                within(key, x, limit).map_err(|_| {
                    invalid(
                        key,
                        x,
                        &format!("must be 0 (off) or between {} and {}", limit.min, limit.max),
                    )
                })?;
            }
        }
        if self.keep_total_mb != 0.0 && self.keep_total_mb < self.max_file_mb {
            return Err(invalid(
                "recorder.keep_total_mb",
                self.keep_total_mb,
                &format!(
                    "must be at least recorder.max_file_mb ({} MiB): the file being written counts",
                    self.max_file_mb
                ),
            ));
        }
        Ok(())
    }
}

impl Default for RecorderConfig {
    fn default() -> Self {
        Self {
            out_dir: "logs".into(),
            chunk_interval_s: 1.0,
            min_free_mb: 16.0,
            max_file_mb: 0.0,
            max_file_s: 0.0,
            keep_total_mb: 0.0,
            sync_chunks: true,
        }
    }
}

/// A configuration that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config {path}: {reason}")]
    Read { path: String, reason: String },
    /// The TOML is malformed, has an unknown key or a value of the wrong type.
    #[error("invalid config {origin}: {reason}")]
    Parse { origin: String, reason: String },
    /// A value is out of range; `key` is its dotted path.
    #[error("invalid config value {key} = {value}: {reason}")]
    Invalid {
        key: String,
        value: String,
        reason: String,
    },
}

impl ConfigError {
    /// The dotted key an [`ConfigError::Invalid`] names.
    pub fn key(&self) -> Option<&str> {
        match self {
            Self::Invalid { key, .. } => Some(key),
            _ => None,
        }
    }
}

pub(crate) fn invalid(
    key: impl Into<String>,
    value: impl fmt::Display,
    reason: &str,
) -> ConfigError {
    ConfigError::Invalid {
        key: key.into(),
        value: value.to_string(),
        reason: reason.into(),
    }
}

fn finite(key: &str, x: f64) -> Result<f64, ConfigError> {
    if x.is_finite() {
        Ok(x)
    } else {
        Err(invalid(key, x, "must be a finite number"))
    }
}

fn positive(key: &str, x: f64) -> Result<f64, ConfigError> {
    finite(key, x)?;
    if x > 0.0 {
        Ok(x)
    } else {
        Err(invalid(key, x, "must be positive"))
    }
}

/// A finite number within `limit` (inclusive).
fn within(key: &str, x: f64, limit: Limit) -> Result<f64, ConfigError> {
    finite(key, x)?;
    if (limit.min..=limit.max).contains(&x) {
        Ok(x)
    } else {
        Err(invalid(
            key,
            x,
            &format!("must be between {} and {}", limit.min, limit.max),
        ))
    }
}

/// `x` is at least one control period of `period_s`.
fn at_least_one_period(key: &str, x: f64, period_s: f64) -> Result<(), ConfigError> {
    if x < period_s * (1.0 - 1e-9) {
        return Err(invalid(
            key,
            x,
            &format!("must be at least one control period ({period_s} s)"),
        ));
    }
    Ok(())
}

fn non_negative(key: &str, x: f64) -> Result<f64, ConfigError> {
    finite(key, x)?;
    if x >= 0.0 {
        Ok(x)
    } else {
        Err(invalid(key, x, "must not be negative"))
    }
}

fn each(
    key: &str,
    xs: &[f64],
    check: fn(&str, f64) -> Result<f64, ConfigError>,
) -> Result<(), ConfigError> {
    for (i, &x) in xs.iter().enumerate() {
        check(&format!("{key}[{i}]"), x)?;
    }
    Ok(())
}

impl ModelConfig {
    /// The parameters this configures (not yet checked).
    pub fn params(&self) -> VesselParams {
        let mut p = VesselParams::preset(self.preset);
        p.m11 = self.m11.unwrap_or(p.m11);
        p.m22 = self.m22.unwrap_or(p.m22);
        p.m23 = self.m23.unwrap_or(p.m23);
        p.m33 = self.m33.unwrap_or(p.m33);
        let d = &mut p.damping;
        d.d11 = self.d11.unwrap_or(d.d11);
        d.d22 = self.d22.unwrap_or(d.d22);
        d.d23 = self.d23.unwrap_or(d.d23);
        d.d32 = self.d32.unwrap_or(d.d32);
        d.d33 = self.d33.unwrap_or(d.d33);
        p.scaled(self.inertia_scale, self.damping_scale)
    }

    /// Checks that the diagonal damping stays positive for every body velocity with
    /// `|u|, |v|, |r| <= max_speed` (beyond it a run counts as diverged): a negative `d11`,
    /// `d22` or `d33` would feed energy into the vessel. `key` names the table in errors.
    pub fn check_damping(&self, key: &str, max_speed: f64) -> Result<(), ConfigError> {
        let d = self.params().damping;
        let s = max_speed;
        // d11 is a0 + a1|u| + a2 u² on [0, s]: its least value is at an end or at the vertex.
        let [a0, a1, a2] = d.d11;
        let mut u_at = vec![0.0, s];
        if a2 > 0.0 && (0.0..s).contains(&(-a1 / (2.0 * a2))) {
            u_at.push(-a1 / (2.0 * a2));
        }
        for u in u_at {
            let v = a0 + a1 * u + a2 * u * u;
            if v.is_nan() || v <= 0.0 {
                return Err(invalid(
                    format!("{key}.d11"),
                    format_args!("{:?}", d.d11),
                    &format!(
                        "the surge damping a0 + a1|u| + a2 u² is {v} at |u| = {u}, within plant.max_speed = {s}; it must stay positive"
                    ),
                ));
            }
        }
        // d22 and d33 are affine in (|v|, |r|) on [0, s]²: least at a corner.
        for (name, c, what) in [("d22", d.d22, "sway"), ("d33", d.d33, "yaw")] {
            for (v, r) in [(0.0, 0.0), (s, 0.0), (0.0, s), (s, s)] {
                let x = c[0] + c[1] * v + c[2] * r;
                if x.is_nan() || x <= 0.0 {
                    return Err(invalid(
                        format!("{key}.{name}"),
                        format_args!("{c:?}"),
                        &format!(
                            "the {what} damping a0 + a1|v| + a2|r| is {x} at |v| = {v}, |r| = {r}, within plant.max_speed = {s}; it must stay positive"
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The model, checked (M symmetric positive definite). `key` names the table in errors.
    pub fn build(&self, key: &str) -> Result<VesselModel, ConfigError> {
        positive(&format!("{key}.inertia_scale"), self.inertia_scale)?;
        positive(&format!("{key}.damping_scale"), self.damping_scale)?;
        for (name, v) in [
            ("m11", self.m11),
            ("m22", self.m22),
            ("m23", self.m23),
            ("m33", self.m33),
        ] {
            if let Some(v) = v {
                finite(&format!("{key}.{name}"), v)?;
            }
        }
        for (name, c) in [
            ("d11", self.d11),
            ("d22", self.d22),
            ("d23", self.d23),
            ("d32", self.d32),
            ("d33", self.d33),
        ] {
            if let Some(c) = c {
                each(&format!("{key}.{name}"), &c, finite)?;
            }
        }
        let p = self.params();
        for (name, v) in [("m11", p.m11), ("m22", p.m22), ("m33", p.m33)] {
            if v <= 0.0 {
                return Err(invalid(
                    format!("{key}.{name}"),
                    v,
                    "inertia must be positive",
                ));
            }
        }
        VesselModel::new(p).map_err(|e| {
            invalid(
                format!("{key}.m23"),
                format_args!("{} (m22={}, m33={})", p.m23, p.m22, p.m33),
                &e.to_string(),
            )
        })
    }
}

impl ControllerConfig {
    /// Checks the controller section (gains, horizons) for a control period of `period_s`;
    /// operator gain changes go through the same checks.
    pub fn validate(&self, period_s: f64) -> Result<(), ConfigError> {
        self.nominal.build("controller.nominal")?;
        each("controller.lambda", &self.lambda, positive)?;
        within("controller.t_d_s", self.t_d_s, limits::T_D_S)?;
        at_least_one_period("controller.t_d_s", self.t_d_s, period_s)?;
        for (key, g) in [
            ("controller.stsmc", &self.stsmc),
            ("controller.mp_stsmc", &self.mp_stsmc),
        ] {
            each(&format!("{key}.k1"), &g.k1, positive)?;
            each(&format!("{key}.k2"), &g.k2, positive)?;
        }
        positive("controller.lmpc.q", self.lmpc.q)?;
        non_negative("controller.lmpc.qd", self.lmpc.qd)?;
        positive("controller.lmpc.r_w", self.lmpc.r_w)?;
        within(
            "controller.lmpc.horizon_s",
            self.lmpc.horizon_s,
            limits::LMPC_HORIZON_S,
        )?;
        at_least_one_period("controller.lmpc.horizon_s", self.lmpc.horizon_s, period_s)?;
        if self.lmpc.horizon_s / period_s > limits::LMPC_HORIZON_STEPS {
            return Err(invalid(
                "controller.lmpc.horizon_s",
                self.lmpc.horizon_s,
                &format!(
                    "spans more than {} control periods",
                    limits::LMPC_HORIZON_STEPS
                ),
            ));
        }
        self.cmpc.validate(period_s)
    }
}

impl CmpcConfig {
    /// Horizon steps and steps per block at the control period `period_s` (validated configs).
    pub fn steps(&self, period_s: f64) -> (usize, usize) {
        let n = (self.horizon_s / period_s).round().max(1.0) as usize;
        let m = (self.block_s / period_s).round().clamp(1.0, n as f64) as usize;
        (n, m)
    }

    fn validate(&self, period_s: f64) -> Result<(), ConfigError> {
        let key = |k: &str| format!("controller.cmpc.{k}");
        // Horizon and blocks shorter than a period are used as one period (any law may be
        // switched to at run time, so nothing here refuses a rate).
        within(&key("horizon_s"), self.horizon_s, limits::CMPC_HORIZON_S)?;
        if self.horizon_s / period_s > limits::CMPC_HORIZON_STEPS {
            return Err(invalid(
                key("horizon_s"),
                self.horizon_s,
                &format!(
                    "spans more than {} control periods",
                    limits::CMPC_HORIZON_STEPS
                ),
            ));
        }
        positive(&key("block_s"), self.block_s)?;
        if self.block_s > self.horizon_s {
            return Err(invalid(
                key("block_s"),
                self.block_s,
                &format!("must not exceed the horizon ({} s)", self.horizon_s),
            ));
        }
        let (n, m) = self.steps(period_s);
        if n.div_ceil(m) as f64 > limits::CMPC_BLOCKS {
            return Err(invalid(
                key("block_s"),
                self.block_s,
                &format!(
                    "makes more than {} blocks of the {} s horizon",
                    limits::CMPC_BLOCKS,
                    self.horizon_s
                ),
            ));
        }
        positive(&key("q"), self.q)?;
        non_negative(&key("qd"), self.qd)?;
        positive(&key("r_w"), self.r_w)?;
        each(&key("axis_weight"), &self.axis_weight, positive)?;
        within(
            &key("mp_stsmc_qp_heading_weight"),
            self.mp_stsmc_qp_heading_weight,
            limits::QP_HEADING_WEIGHT,
        )?;
        within(
            &key("max_iter"),
            f64::from(self.max_iter),
            limits::CMPC_MAX_ITER,
        )?;
        within(&key("tolerance"), self.tolerance, limits::CMPC_TOLERANCE)?;
        within(
            &key("time_budget_s"),
            self.time_budget_s,
            limits::CMPC_TIME_BUDGET_S,
        )?;
        Ok(())
    }

    /// The solve time budget in use (s): the configured one, but never more than half the
    /// control period `period_s`.
    pub fn time_budget_used_s(&self, period_s: f64) -> f64 {
        self.time_budget_s.min(0.5 * period_s)
    }
}

impl ReferenceConfig {
    /// Eq. 27 with the paper's parameters.
    pub fn paper() -> Self {
        Self::Paper {
            x_d_m: default_x_d(),
            y_amplitude_m: default_y_amp(),
            psi_amplitude_rad: default_psi_amp(),
            period_s: default_period(),
        }
    }

    /// The trajectory this configures.
    pub fn build(&self) -> Reference {
        match *self {
            Self::Paper {
                x_d_m,
                y_amplitude_m,
                psi_amplitude_rad,
                period_s,
            } => Reference::Paper(PaperTrajectory {
                x_d_m,
                y_amplitude_m,
                psi_amplitude_rad,
                omega_rad_s: 2.0 * PI / period_s,
            }),
            Self::StationKeeping { eta_d } => Reference::StationKeeping(StationKeeping {
                eta_d: Vec3::from(eta_d),
            }),
        }
    }
}

/// Refuses an array longer than its key holds: serde fills a fixed-size array from the first
/// elements and ignores the rest (a shorter one is a parse error already). Compares every array
/// of the input with the same key of the parsed config serialised back, so every key — nested
/// tables and arrays of tables included — is checked by one rule.
fn check_array_lengths(text: &str, cfg: &Config) -> Result<(), ConfigError> {
    // Both parse: `text` parsed as a Config, and a Config always serialises (see `to_toml`).
    let (Ok(input), Ok(parsed)) = (
        toml::from_str::<toml::Table>(text),
        toml::Table::try_from(cfg),
    ) else {
        return Ok(());
    };
    compare_tables(&input, &parsed, "")
}

fn compare_tables(
    input: &toml::Table,
    parsed: &toml::Table,
    path: &str,
) -> Result<(), ConfigError> {
    for (key, value) in input {
        if let Some(kept) = parsed.get(key) {
            let key = if path.is_empty() {
                key.clone()
            } else {
                format!("{path}.{key}")
            };
            compare_values(value, kept, &key)?;
        }
    }
    Ok(())
}

fn compare_values(input: &toml::Value, parsed: &toml::Value, key: &str) -> Result<(), ConfigError> {
    use toml::Value;
    match (input, parsed) {
        (Value::Table(i), Value::Table(p)) => compare_tables(i, p, key),
        (Value::Array(i), Value::Array(p)) if i.len() != p.len() => Err(invalid(
            key,
            input,
            &format!("expected {} values, got {}", p.len(), i.len()),
        )),
        (Value::Array(i), Value::Array(p)) => i
            .iter()
            .zip(p)
            .enumerate()
            .try_for_each(|(n, (i, p))| compare_values(i, p, &format!("{key}[{n}]"))),
        _ => Ok(()),
    }
}

impl Config {
    /// Parses TOML (strict) and validates it. `origin` names the source in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let cfg: Config = toml::from_str(text).map_err(|e| ConfigError::Parse {
            origin: origin.into(),
            reason: e.to_string().trim_end().into(),
        })?;
        check_array_lengths(text, &cfg)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Reads and validates a file, or, when `path` is `None`, returns the paper scenario: the
    /// default, which configs/paper.toml ([`PAPER_TOML`]) writes out (tests/config_errors.rs
    /// parses the file and checks that it is the default, so the two cannot drift apart).
    pub fn load(path: Option<&Path>) -> Result<Self, ConfigError> {
        match path {
            // Not parsing the file at run time saves a third of the start-up of `asv sim`
            // (1.5 M instructions of 3.3 M).
            None => Ok(Self::paper()),
            Some(p) => {
                let text = std::fs::read_to_string(p).map_err(|e| ConfigError::Read {
                    path: p.display().to_string(),
                    reason: e.to_string(),
                })?;
                Self::from_toml(&text, &p.display().to_string())
            }
        }
    }

    /// The paper scenario.
    pub fn paper() -> Self {
        Self::default()
    }

    /// Controller period Ts (s).
    pub fn control_period_s(&self) -> f64 {
        1.0 / self.rates.control_hz
    }

    /// Physics substeps per control period.
    pub fn substeps(&self) -> u32 {
        (self.rates.physics_hz / self.rates.control_hz).round() as u32
    }

    /// Physics step (s).
    pub fn physics_dt_s(&self) -> f64 {
        1.0 / self.rates.physics_hz
    }

    /// The watchdog time in use (ns): the configured one, but never less than two control
    /// periods plus a physics step, so a slow control rate does not trip it between commands.
    pub fn watchdog_ns(&self) -> u64 {
        let floor = 2.0 * self.control_period_s() + self.physics_dt_s();
        (self.runtime.watchdog_s.max(floor) * 1e9) as u64
    }

    /// The heartbeat timeout in use (s): the configured one, but never less than four control
    /// periods (the plant beats once a tick).
    pub fn heartbeat_timeout_s(&self) -> f64 {
        self.runtime
            .heartbeat_timeout_s
            .max(4.0 * self.control_period_s())
    }

    /// The controller's plant-silence timeout in use (s): the configured one, but never less than
    /// two control periods.
    pub fn silence_timeout_s(&self) -> f64 {
        self.runtime
            .silence_timeout_s
            .max(2.0 * self.control_period_s())
    }

    /// Whether the run has no fixed length (`duration_s = 0`: until stopped).
    pub fn until_stopped(&self) -> bool {
        self.duration_s == 0.0
    }

    /// Number of control steps in a run (0 when it runs until stopped).
    pub fn control_steps(&self) -> u64 {
        (self.duration_s * self.rates.control_hz).round() as u64
    }

    /// The controller's nominal model (validated configs only).
    pub fn nominal_model(&self) -> VesselModel {
        self.controller
            .nominal
            .build("controller.nominal")
            .unwrap_or_else(|_| VesselModel::preset(self.controller.nominal.preset))
    }

    /// The simulated vessel (validated configs only).
    pub fn plant_model(&self) -> VesselModel {
        self.plant
            .model
            .build("plant.model")
            .unwrap_or_else(|_| VesselModel::preset(self.plant.model.preset))
    }

    /// Checks every value; the error names the first offending key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.name.trim().is_empty() {
            return Err(invalid("name", "\"\"", "must not be empty"));
        }
        if !self.until_stopped() {
            within("duration_s", self.duration_s, limits::DURATION_S)?;
        }
        within(
            "rates.physics_hz",
            self.rates.physics_hz,
            limits::PHYSICS_HZ,
        )?;
        within(
            "rates.control_hz",
            self.rates.control_hz,
            limits::CONTROL_HZ,
        )?;
        let period_s = self.control_period_s();
        if !self.until_stopped() {
            at_least_one_period("duration_s", self.duration_s, period_s)?;
        }
        let ratio = self.rates.physics_hz / self.rates.control_hz;
        if ratio < 1.0 - 1e-9 || (ratio - ratio.round()).abs() > 1e-9 * ratio {
            return Err(invalid(
                "rates.control_hz",
                self.rates.control_hz,
                &format!(
                    "physics rate {} Hz must be a whole multiple of the control rate",
                    self.rates.physics_hz
                ),
            ));
        }
        match self.reference {
            ReferenceConfig::Paper {
                x_d_m,
                y_amplitude_m,
                psi_amplitude_rad,
                period_s,
            } => {
                finite("reference.x_d_m", x_d_m)?;
                finite("reference.y_amplitude_m", y_amplitude_m)?;
                finite("reference.psi_amplitude_rad", psi_amplitude_rad)?;
                within("reference.period_s", period_s, limits::REFERENCE_PERIOD_S)?;
            }
            ReferenceConfig::StationKeeping { eta_d } => each("reference.eta_d", &eta_d, finite)?,
        }
        let p = &self.plant;
        p.model.build("plant.model")?;
        non_negative("plant.disturbance_scale", p.disturbance_scale)?;
        p.disturbance.validate(p.disturbance_scale, p.max_speed)?;
        self.allocation.validate()?;
        each("plant.initial_eta", &p.initial_eta, finite)?;
        each("plant.initial_nu", &p.initial_nu, finite)?;
        positive("plant.max_speed", p.max_speed)?;
        p.model.check_damping("plant.model", p.max_speed)?;
        self.controller
            .nominal
            .check_damping("controller.nominal", p.max_speed)?;
        if let Some(l) = &self.actuator.thrust_limit {
            each("actuator.thrust_limit", l, positive)?;
        }
        if let Some(l) = &self.actuator.rate_limit {
            each("actuator.rate_limit", l, positive)?;
        }
        self.controller.validate(period_s)?;
        let r = &self.runtime;
        let valid_instance = !r.instance.is_empty()
            && r.instance.len() <= 64
            && r.instance
                .chars()
                .all(|ch| ch.is_ascii_alphanumeric() || ch == '-' || ch == '_');
        if !valid_instance {
            return Err(invalid(
                "runtime.instance",
                format!("{:?}", r.instance),
                "must be 1-64 characters of [A-Za-z0-9_-]",
            ));
        }
        within("runtime.watchdog_s", r.watchdog_s, limits::WATCHDOG_S)?;
        within(
            "runtime.silence_timeout_s",
            r.silence_timeout_s,
            limits::SILENCE_TIMEOUT_S,
        )?;
        within(
            "runtime.heartbeat_timeout_s",
            r.heartbeat_timeout_s,
            limits::HEARTBEAT_TIMEOUT_S,
        )?;
        within(
            "runtime.stats_interval_s",
            r.stats_interval_s,
            limits::STATS_INTERVAL_S,
        )?;
        if r.stats_interval_s / period_s > limits::STATS_WINDOW_TICKS {
            return Err(invalid(
                "runtime.stats_interval_s",
                r.stats_interval_s,
                &format!(
                    "spans more than {} control periods (the timing buffer)",
                    limits::STATS_WINDOW_TICKS
                ),
            ));
        }
        for (i, &cpu) in r.cpu_affinity.iter().enumerate() {
            if cpu >= MAX_CPUS {
                return Err(invalid(
                    format!("runtime.cpu_affinity[{i}]"),
                    cpu,
                    &format!("must be a CPU number below {MAX_CPUS}"),
                ));
            }
        }
        if r.spin_margin_us as f64 >= period_s * 1e6 {
            return Err(invalid(
                "runtime.spin_margin_us",
                r.spin_margin_us,
                "must be shorter than the control period",
            ));
        }
        if !(0..=99).contains(&r.sched_fifo_priority) {
            return Err(invalid(
                "runtime.sched_fifo_priority",
                r.sched_fifo_priority,
                "must be 0 (off) or 1-99",
            ));
        }
        if self.recorder.out_dir.is_empty() {
            return Err(invalid("recorder.out_dir", "\"\"", "must not be empty"));
        }
        within(
            "recorder.chunk_interval_s",
            self.recorder.chunk_interval_s,
            limits::CHUNK_INTERVAL_S,
        )?;
        self.recorder.validate_storage()?;
        self.operator_requests()?;
        self.gateway.validate()?;
        self.shore.validate()?;
        self.sensors.validate(self.rates.control_hz)?;
        self.estimator.validate()
    }

    /// The `[[operator]]` entries parsed, each checked against the settings the ones before it
    /// leave (so a scripted gain change that would be refused is a configuration error), with
    /// `at_s` not decreasing. Errors name `operator[i].at_s` or `operator[i].request`.
    pub fn operator_requests(&self) -> Result<Vec<ScriptedRequest>, ConfigError> {
        if self.operator.len() > limits::OPERATOR_ENTRIES {
            return Err(invalid(
                "operator",
                self.operator.len(),
                &format!("at most {} entries", limits::OPERATOR_ENTRIES),
            ));
        }
        let period_s = self.control_period_s();
        let mut settings = Settings::from_config(self);
        let mut previous = 0.0;
        let mut script = Vec::with_capacity(self.operator.len());
        for (i, entry) in self.operator.iter().enumerate() {
            let key = format!("operator[{i}].at_s");
            within(&key, entry.at_s, limits::OPERATOR_AT_S)?;
            if entry.at_s < previous {
                return Err(invalid(
                    key,
                    entry.at_s,
                    &format!("must not be earlier than the entry before it ({previous} s)"),
                ));
            }
            previous = entry.at_s;
            let refused = |r: Refusal| {
                invalid(
                    format!("operator[{i}].request"),
                    format_args!("{:?}", entry.request),
                    &r.to_string(),
                )
            };
            let request = Request::parse(&entry.request).map_err(refused)?;
            if let Some(next) = settings.apply(&request, period_s).map_err(refused)? {
                settings = next;
            }
            script.push(ScriptedRequest {
                at_s: entry.at_s,
                request,
            });
        }
        Ok(script)
    }

    /// The configuration as TOML (stored in logs so that a log is enough to re-run it).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| format!("# config could not be serialised: {e}\n"))
    }
}
