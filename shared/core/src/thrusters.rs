//! `[allocation]`: the vessel's thrusters, for allocating the laws' generalized force among
//! them (`asv_controller::allocation`). `layout = "ideal"` (the default: the paper's vessel,
//! τ applied as it is) has none; the presets and `layout = "custom"` with
//! `[[allocation.thruster]]` tables describe real ones (docs/allocation.md, with sources).

use serde::{Deserialize, Serialize};

use crate::config::{ConfigError, invalid};
use crate::model::{Mat3, Vec3};

/// Most thrusters in one layout.
pub const MAX_THRUSTERS: usize = 8;

/// `[allocation]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AllocationConfig {
    pub layout: Layout,
    /// Weights `Q` of the error between achieved and commanded `[X, Y, N]`.
    pub error_weight: [f64; 3],
    /// Weight `ε` of the thrusts' effort `½ ε fᵀ f` beside the error.
    pub effort_weight: f64,
    /// The thrusters of `layout = "custom"` (`[[allocation.thruster]]`; last, as TOML wants
    /// arrays of tables).
    pub thruster: Vec<ThrusterConfig>,
}

impl Default for AllocationConfig {
    fn default() -> Self {
        Self {
            layout: Layout::Ideal,
            error_weight: [1.0, 1.0, 1.0],
            effort_weight: 1e-6,
            thruster: Vec::new(),
        }
    }
}

/// Which thrusters (`allocation.layout`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Layout {
    /// No thrusters: the generalized force is applied as it is (the paper's assumption).
    #[default]
    Ideal,
    /// Maritime Robotics' Otter USV: two fixed stern propellers, no sideways thrust, as
    /// published in Fossen's Python Vehicle Simulator (`vehicles/otter.py`).
    Otter,
    /// Four fixed thrusters at the corners, each 45° off the centre line: an illustrative
    /// fully actuated layout.
    VectoredFour,
    /// `[[allocation.thruster]]`.
    Custom,
}

/// The rank of `thrusters`' `B` (3: they push in every direction and turn) and the axis
/// (`surge`, `sway` or `yaw`) they can push least along.
pub fn rank(thrusters: &[ThrusterConfig]) -> (usize, &'static str) {
    let mut bbt = Mat3::zeros();
    for t in thrusters {
        let b = t.column();
        bbt += b * b.transpose();
    }
    let eigen = bbt.symmetric_eigen();
    let scale = eigen.eigenvalues.amax().max(f64::MIN_POSITIVE);
    let rank = eigen
        .eigenvalues
        .iter()
        .filter(|&&l| l > 1e-9 * scale)
        .count();
    let weakest = eigen.eigenvalues.imin();
    let axis = eigen.eigenvectors.column(weakest).iamax();
    (rank, ["surge", "sway", "yaw"][axis])
}

impl Layout {
    /// The name in config (`allocation.layout`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Ideal => "ideal",
            Self::Otter => "otter",
            Self::VectoredFour => "vectored-four",
            Self::Custom => "custom",
        }
    }
}

/// One fixed thruster: where it is, which way it pushes, how hard.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThrusterConfig {
    pub name: String,
    /// Position in the body frame (m): forward of the origin.
    pub x_m: f64,
    /// Position in the body frame (m): to starboard of the origin.
    pub y_m: f64,
    /// Direction of positive thrust from the bow, positive to starboard (rad; π/2 for a tunnel
    /// thruster pushing to starboard).
    #[serde(default)]
    pub angle_rad: f64,
    /// Largest forward (positive) thrust (N).
    pub max_forward_n: f64,
    /// Largest reverse thrust (N, a magnitude: real propellers push less astern).
    pub max_reverse_n: f64,
    /// Largest change of thrust (N/s); absent = as fast as commanded.
    #[serde(default)]
    pub rate_n_s: Option<f64>,
    /// Time constant of the thrust following its command (s); 0 = at once.
    #[serde(default)]
    pub time_constant_s: f64,
}

/// g as Fossen's simulator takes it (m/s²).
const G: f64 = 9.81;
/// The Otter's propellers' lever arm from the centre line (m), `y_pont` in otter.py.
pub const OTTER_LEVER_ARM_M: f64 = 0.395;
/// The Otter's largest thrust per propeller (N): half of its 24.4 kgf bollard pull, forward.
pub const OTTER_MAX_FORWARD_N: f64 = 0.5 * 24.4 * G;
/// The Otter's largest astern thrust per propeller (N): half of 13.6 kgf.
pub const OTTER_MAX_REVERSE_N: f64 = 0.5 * 13.6 * G;

impl AllocationConfig {
    /// The layout's thrusters (none for `ideal`). Allocates: for start-up.
    pub fn thrusters(&self) -> Vec<ThrusterConfig> {
        let fixed =
            |name: &str, x_m, y_m, angle_rad, max_forward_n, max_reverse_n, tc| ThrusterConfig {
                name: name.into(),
                x_m,
                y_m,
                angle_rad,
                max_forward_n,
                max_reverse_n,
                rate_n_s: None,
                time_constant_s: tc,
            };
        let q = std::f64::consts::FRAC_PI_4;
        match self.layout {
            Layout::Ideal => Vec::new(),
            // otter.py gives the lever arms only; x does not enter B for thrust along the hull.
            Layout::Otter => [
                ("port", -OTTER_LEVER_ARM_M),
                ("starboard", OTTER_LEVER_ARM_M),
            ]
            .into_iter()
            .map(|(name, y)| {
                fixed(
                    name,
                    0.0,
                    y,
                    0.0,
                    OTTER_MAX_FORWARD_N,
                    OTTER_MAX_REVERSE_N,
                    1.0,
                )
            })
            .collect(),
            Layout::VectoredFour => [
                ("front-port", 0.5, -0.3, q),
                ("front-starboard", 0.5, 0.3, -q),
                ("rear-port", -0.5, -0.3, -q),
                ("rear-starboard", -0.5, 0.3, q),
            ]
            .into_iter()
            .map(|(name, x, y, a)| fixed(name, x, y, a, 40.0, 30.0, 0.2))
            .collect(),
            Layout::Custom => self.thruster.clone(),
        }
    }

    /// Checks every key; the error names the first bad one.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (i, w) in self.error_weight.iter().enumerate() {
            if !(w.is_finite() && *w > 0.0 && *w <= 1e6) {
                return Err(invalid(
                    format!("allocation.error_weight[{i}]"),
                    w,
                    "must be above 0 and at most 1e6",
                ));
            }
        }
        let e = self.effort_weight;
        if !(e.is_finite() && (1e-12..=1.0).contains(&e)) {
            return Err(invalid("allocation.effort_weight", e, "must be 1e-12 to 1"));
        }
        let n = self.thruster.len();
        match (self.layout, n) {
            (Layout::Custom, 0) => {
                return Err(invalid(
                    "allocation.thruster",
                    "[]",
                    "layout = \"custom\" needs at least one [[allocation.thruster]]",
                ));
            }
            (Layout::Custom, _) => {}
            (_, 0) => return self.check_rank(),
            (_, _) => {
                return Err(invalid(
                    "allocation.thruster",
                    format!("{n} tables"),
                    "only with layout = \"custom\"",
                ));
            }
        }
        if n > MAX_THRUSTERS {
            return Err(invalid(
                "allocation.thruster",
                format!("{n} tables"),
                &format!("at most {MAX_THRUSTERS} thrusters"),
            ));
        }
        for (i, t) in self.thruster.iter().enumerate() {
            t.validate(&format!("allocation.thruster[{i}]"))?;
            if self.thruster[..i].iter().any(|o| o.name == t.name) {
                return Err(invalid(
                    format!("allocation.thruster[{i}].name"),
                    &t.name,
                    "names another thruster too",
                ));
            }
        }
        self.check_rank()
    }

    /// The laws track x, y and ψ independently, which takes thrusters that push in every
    /// direction and turn: `B` of rank 3. A layout of lower rank is refused, naming the axis it
    /// cannot push (path following for such vessels is not built yet).
    fn check_rank(&self) -> Result<(), ConfigError> {
        let thrusters = self.thrusters();
        if thrusters.is_empty() {
            return Ok(());
        }
        let (rank, weakest) = rank(&thrusters);
        if rank == 3 {
            return Ok(());
        }
        Err(invalid(
            "allocation.layout",
            self.layout.name(),
            &format!(
                "its thrusters' B has rank {rank}: no {weakest} force, and the laws track x, y \
                 and ψ independently, which needs rank 3 (path following for such vessels is \
                 not built yet)"
            ),
        ))
    }
}

impl ThrusterConfig {
    /// This thruster's column of `B`: what a newton of its thrust does to `[X, Y, N]`.
    pub fn column(&self) -> Vec3 {
        let (s, c) = self.angle_rad.sin_cos();
        Vec3::new(c, s, self.x_m * s - self.y_m * c)
    }

    fn validate(&self, key: &str) -> Result<(), ConfigError> {
        if self.name.trim().is_empty() || self.name.len() > 64 {
            return Err(invalid(
                format!("{key}.name"),
                &self.name,
                "1 to 64 characters",
            ));
        }
        let check = |field: &str, x: f64, ok: bool, reason: &str| {
            if x.is_finite() && ok {
                Ok(())
            } else {
                Err(invalid(format!("{key}.{field}"), x, reason))
            }
        };
        check(
            "x_m",
            self.x_m,
            self.x_m.abs() <= 1000.0,
            "must be within ±1000 m",
        )?;
        check(
            "y_m",
            self.y_m,
            self.y_m.abs() <= 1000.0,
            "must be within ±1000 m",
        )?;
        check(
            "angle_rad",
            self.angle_rad,
            self.angle_rad.abs() <= 10.0,
            "must be within ±10 rad",
        )?;
        let f = self.max_forward_n;
        check(
            "max_forward_n",
            f,
            f > 0.0 && f <= 1e7,
            "must be above 0 and at most 1e7 N",
        )?;
        let r = self.max_reverse_n;
        check(
            "max_reverse_n",
            r,
            (0.0..=1e7).contains(&r),
            "must be 0 to 1e7 N",
        )?;
        if let Some(rate) = self.rate_n_s {
            check(
                "rate_n_s",
                rate,
                rate > 0.0 && rate <= 1e9,
                "must be above 0 N/s",
            )?;
        }
        let tc = self.time_constant_s;
        check(
            "time_constant_s",
            tc,
            (0.0..=100.0).contains(&tc),
            "must be 0 to 100 s",
        )?;
        Ok(())
    }
}
