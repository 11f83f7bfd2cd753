//! Operator requests and settings on the wire: encoding into the fixed-size messages of
//! [`crate::messages`] and decoding them back. Decoding trusts nothing: a crafted message (an
//! unknown kind, a length past its array, a non-finite value) is a [`Refusal`], never a panic,
//! and a decoded request passes the same checks as a parsed one.

use super::{
    GainChange, GainChanges, GainKey, MAX_GAIN_CHANGES, MAX_WAYPOINTS, OperatorMode,
    ReferenceRequest, Refusal, Request, RequestKind, Route, Settings, Waypoint,
};
use crate::config::{ControllerConfig, LawKind, ReferenceConfig};
use crate::messages::{
    GainsWire, OperatorRequestMsg, ReferenceKind, RouteWire, SettingsMsg, StatusMsg,
};

/// A value with a fixed-size wire form (a field of a message).
pub trait Wire: Sized {
    type Msg;
    fn to_wire(&self) -> Self::Msg;
    /// The value a wire form carries, with every check its constructor makes.
    fn from_wire(w: &Self::Msg) -> Result<Self, Refusal>;
}

/// A request as an `OperatorRequestMsg`.
pub trait RequestWire: Sized {
    /// The wire form of the request, numbered `id`.
    fn encode(&self, id: u64) -> OperatorRequestMsg;
    /// The request a wire message carries, checked as `Request::parse` checks it.
    fn decode(m: &OperatorRequestMsg) -> Result<Self, Refusal>;
}

/// The controller's settings as a `SettingsMsg`, and their part of a status.
pub trait SettingsWire: Sized {
    /// The wire form of the settings (stamps zero: the publisher stamps them).
    fn encode(&self) -> SettingsMsg;
    /// The settings a wire message carries: `base` (the receiver's configuration) with the
    /// message's law, gains and reference, validated for a control period of `period_s`.
    fn decode(m: &SettingsMsg, base: &ControllerConfig, period_s: f64) -> Result<Self, Refusal>;
    /// Writes the settings' part of a status: law, reference kind (`configured` resolved to
    /// the configured kind), seq and the gains of the settings' law.
    fn fill_status(&self, configured: &ReferenceConfig, status: &mut StatusMsg);
}

fn malformed(field: &'static str) -> Refusal {
    Refusal::Malformed { field }
}

impl Wire for Route {
    type Msg = RouteWire;

    fn to_wire(&self) -> RouteWire {
        let mut w = RouteWire {
            len: self.points().len() as u32,
            arrival_radius_m: self.arrival_radius_m,
            ..RouteWire::default()
        };
        for (slot, p) in w.points.iter_mut().zip(self.points()) {
            *slot = [p.x, p.y, p.psi, p.speed];
        }
        w
    }

    /// The route a wire message carries, with every check of [`Route::new`].
    fn from_wire(w: &RouteWire) -> Result<Self, Refusal> {
        let len = w.len as usize;
        if len > MAX_WAYPOINTS {
            return Err(Refusal::WaypointCount { count: len });
        }
        let mut points = [Waypoint::default(); MAX_WAYPOINTS];
        for (p, [x, y, psi, speed]) in points.iter_mut().zip(w.points) {
            *p = Waypoint { x, y, psi, speed };
        }
        Self::new(&points[..len], w.arrival_radius_m)
    }
}

impl Wire for GainChanges {
    type Msg = GainsWire;

    fn to_wire(&self) -> GainsWire {
        let mut w = GainsWire {
            len: self.as_slice().len() as u32,
            ..GainsWire::default()
        };
        for (i, c) in self.as_slice().iter().enumerate() {
            w.key[i] = GainKey::ALL.iter().position(|k| *k == c.key).unwrap_or(0) as u32;
            w.axis[i] = c.axis.map_or(GainsWire::ALL_AXES, |a| a as u32);
            w.value[i] = c.value;
        }
        w
    }

    /// The gain changes a wire message carries (values are checked when applied).
    fn from_wire(w: &GainsWire) -> Result<Self, Refusal> {
        let len = w.len as usize;
        if len == 0 || len > MAX_GAIN_CHANGES {
            return Err(Refusal::GainCount { count: len });
        }
        let blank = GainChange {
            key: GainKey::Lambda,
            axis: None,
            value: 0.0,
        };
        let mut changes = [blank; MAX_GAIN_CHANGES];
        for (i, slot) in changes.iter_mut().enumerate().take(len) {
            let key = *GainKey::ALL
                .get(w.key[i] as usize)
                .ok_or(Refusal::UnknownGain)?;
            let axis = match w.axis[i] {
                GainsWire::ALL_AXES => None,
                a if a < 3 && key.per_axis() => Some(a as usize),
                _ => return Err(Refusal::UnknownGain),
            };
            *slot = GainChange {
                key,
                axis,
                value: w.value[i],
            };
        }
        Self::new(&changes[..len])
    }
}

impl RequestWire for Request {
    /// The wire form of the request, numbered `id`.
    fn encode(&self, id: u64) -> OperatorRequestMsg {
        let mut m = OperatorRequestMsg {
            id,
            kind: RequestKind::of(self) as u32,
            ..OperatorRequestMsg::default()
        };
        match self {
            Self::Status | Self::Reference(ReferenceRequest::Paper) => {}
            Self::Mode(mode) => {
                m.arg = OperatorMode::ALL
                    .iter()
                    .position(|x| x == mode)
                    .unwrap_or(0) as u32
            }
            Self::Law(law) => m.arg = law.id(),
            Self::Reference(ReferenceRequest::Station { eta_d }) => m.eta_d = *eta_d,
            Self::Reference(ReferenceRequest::Route(route)) => m.route = route.to_wire(),
            Self::Gains(g) => m.gains = g.to_wire(),
        }
        m
    }

    /// The request a wire message carries, checked as [`Request::parse`] checks it.
    fn decode(m: &OperatorRequestMsg) -> Result<Self, Refusal> {
        let kind = RequestKind::from_u32(m.kind).ok_or(malformed("kind"))?;
        let request = match kind {
            RequestKind::Status => Self::Status,
            RequestKind::Mode => Self::Mode(
                *OperatorMode::ALL
                    .get(m.arg as usize)
                    .ok_or(Refusal::UnknownMode)?,
            ),
            RequestKind::Law => Self::Law(LawKind::from_id(m.arg).ok_or(Refusal::UnknownLaw)?),
            RequestKind::ReferencePaper => Self::Reference(ReferenceRequest::Paper),
            RequestKind::ReferenceStation => {
                Self::Reference(ReferenceRequest::Station { eta_d: m.eta_d })
            }
            RequestKind::ReferenceRoute => {
                Self::Reference(ReferenceRequest::Route(Route::from_wire(&m.route)?))
            }
            RequestKind::Gains => Self::Gains(GainChanges::from_wire(&m.gains)?),
        };
        request.check()?;
        Ok(request)
    }
}

impl SettingsWire for Settings {
    /// The wire form of the settings (stamps zero: the publisher stamps them).
    fn encode(&self) -> SettingsMsg {
        let c = &self.controller;
        let mut m = SettingsMsg {
            seq: self.seq,
            law: c.law.id(),
            reference_kind: ReferenceKind::of(self.reference.as_ref()) as u32,
            lambda: c.lambda,
            t_d_s: c.t_d_s,
            stsmc_k1: c.stsmc.k1,
            stsmc_k2: c.stsmc.k2,
            mp_stsmc_k1: c.mp_stsmc.k1,
            mp_stsmc_k2: c.mp_stsmc.k2,
            lmpc_q: c.lmpc.q,
            lmpc_qd: c.lmpc.qd,
            lmpc_r_w: c.lmpc.r_w,
            ..SettingsMsg::default()
        };
        match &self.reference {
            Some(ReferenceRequest::Station { eta_d }) => m.eta_d = *eta_d,
            Some(ReferenceRequest::Route(r)) => m.route = r.to_wire(),
            _ => {}
        }
        m
    }

    /// The settings a wire message carries: `base` (the receiver's configuration) with the
    /// message's law, gains and reference, validated for a control period of `period_s`.
    fn decode(m: &SettingsMsg, base: &ControllerConfig, period_s: f64) -> Result<Self, Refusal> {
        let mut c = *base;
        c.law = LawKind::from_id(m.law).ok_or(Refusal::UnknownLaw)?;
        c.lambda = m.lambda;
        c.t_d_s = m.t_d_s;
        c.stsmc.k1 = m.stsmc_k1;
        c.stsmc.k2 = m.stsmc_k2;
        c.mp_stsmc.k1 = m.mp_stsmc_k1;
        c.mp_stsmc.k2 = m.mp_stsmc_k2;
        c.lmpc.q = m.lmpc_q;
        c.lmpc.qd = m.lmpc_qd;
        c.lmpc.r_w = m.lmpc_r_w;
        c.validate(period_s)
            .map_err(|e| Refusal::Gain(super::GainError::from(e)))?;
        let kind = ReferenceKind::from_u32(m.reference_kind).ok_or(malformed("reference_kind"))?;
        let reference = match kind {
            ReferenceKind::Configured => None,
            ReferenceKind::Paper => Some(ReferenceRequest::Paper),
            ReferenceKind::Station => Some(ReferenceRequest::Station { eta_d: m.eta_d }),
            ReferenceKind::Route => Some(ReferenceRequest::Route(Route::from_wire(&m.route)?)),
            ReferenceKind::Hold => return Err(malformed("reference_kind")),
        };
        if let Some(r) = reference {
            Request::Reference(r).check()?;
        }
        Ok(Self {
            seq: m.seq,
            controller: c,
            reference,
        })
    }

    /// Writes the settings' part of a status: law, reference kind (`configured` resolved to
    /// the configured kind), seq and the gains of the settings' law.
    fn fill_status(&self, configured: &ReferenceConfig, status: &mut StatusMsg) {
        let c = &self.controller;
        status.settings_law = c.law.id();
        status.settings_seq = self.seq;
        status.reference_kind = match ReferenceKind::of(self.reference.as_ref()) {
            ReferenceKind::Configured => ReferenceKind::of_config(configured),
            k => k,
        } as u32;
        status.lambda = c.lambda;
        let (k1, k2) = match c.law {
            LawKind::Stsmc => (c.stsmc.k1, c.stsmc.k2),
            LawKind::MpStsmc | LawKind::MpStsmcQp => (c.mp_stsmc.k1, c.mp_stsmc.k2),
            LawKind::SmMpc | LawKind::Lmpc | LawKind::Cmpc => ([0.0; 3], [0.0; 3]),
        };
        status.k1 = k1;
        status.k2 = k2;
        status.t_d_s = c.t_d_s;
        status.lmpc_q = c.lmpc.q;
        status.lmpc_qd = c.lmpc.qd;
        status.lmpc_r_w = c.lmpc.r_w;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Config;

    fn period() -> f64 {
        1.0 / Config::paper().rates.control_hz
    }

    fn square() -> Route {
        let p = |x, y| Waypoint {
            x,
            y,
            psi: 0.5,
            speed: 0.4,
        };
        Route::new(&[p(5.0, 0.0), p(5.0, 5.0), p(0.0, 5.0), p(0.0, 0.0)], 0.3).expect("route")
    }

    #[test]
    fn every_request_kind_survives_the_wire() {
        let requests = [
            "status",
            "mode estop",
            "mode hold",
            "law lmpc",
            "reference paper",
            "reference station 1 -2 0.5",
            "gains k1.sway=3 lambda=2.5 t_d=0.2",
        ];
        for text in requests {
            let r = Request::parse(text).expect(text);
            assert_eq!(Request::decode(&r.encode(7)), Ok(r), "{text}");
            assert_eq!(
                RequestKind::from_u32(r.encode(7).kind),
                Some(RequestKind::of(&r))
            );
        }
        let route = Request::Reference(ReferenceRequest::Route(square()));
        assert_eq!(Request::decode(&route.encode(1)), Ok(route));
    }

    #[test]
    fn crafted_requests_are_refused_not_panics() {
        let base = Request::parse("gains k1=2").expect("gains").encode(1);
        let mut m = base;
        m.kind = 99;
        assert_eq!(
            Request::decode(&m),
            Err(Refusal::Malformed { field: "kind" })
        );
        let mut m = base;
        m.gains.len = 1000;
        assert_eq!(Request::decode(&m), Err(Refusal::GainCount { count: 1000 }));
        let mut m = base;
        m.gains.key[0] = 77;
        assert_eq!(Request::decode(&m), Err(Refusal::UnknownGain));
        let mut m = Request::parse("gains t_d=0.2").expect("t_d").encode(1);
        m.gains.axis[0] = 1; // t_d has no axes
        assert_eq!(Request::decode(&m), Err(Refusal::UnknownGain));
        let mut m = Request::parse("law stsmc").expect("law").encode(1);
        m.arg = 0;
        assert_eq!(Request::decode(&m), Err(Refusal::UnknownLaw));
        let mut m = Request::parse("mode auto").expect("mode").encode(1);
        m.arg = 3;
        assert_eq!(Request::decode(&m), Err(Refusal::UnknownMode));
        let mut m = Request::parse("reference station 0 0 0")
            .expect("station")
            .encode(1);
        m.eta_d[1] = f64::NAN;
        assert_eq!(Request::decode(&m), Err(Refusal::StationPose));

        let mut m = Request::Reference(ReferenceRequest::Route(square())).encode(1);
        m.route.len = u32::MAX;
        assert!(matches!(
            Request::decode(&m),
            Err(Refusal::WaypointCount { .. })
        ));
        m.route.len = 4;
        m.route.points[2][0] = f64::INFINITY;
        assert_eq!(
            Request::decode(&m),
            Err(Refusal::Waypoint {
                index: 2,
                field: "x"
            })
        );
    }

    #[test]
    fn settings_survive_the_wire_and_bad_ones_are_refused() {
        let cfg = Config::paper();
        let s0 = Settings::from_config(&cfg);
        let s1 = s0
            .apply(&Request::parse("law stsmc").expect("law"), period())
            .expect("ok")
            .expect("change");
        let s2 = s1
            .apply(&Request::parse("gains k2.yaw=0.7").expect("g"), period())
            .expect("ok")
            .expect("change");
        let s3 = s2
            .apply(
                &Request::Reference(ReferenceRequest::Route(square())),
                period(),
            )
            .expect("ok")
            .expect("change");
        for s in [s0, s1, s2, s3] {
            assert_eq!(
                Settings::decode(&s.encode(), &cfg.controller, period()),
                Ok(s)
            );
        }
        let mut m = s3.encode();
        m.lambda[0] = -1.0;
        assert!(matches!(
            Settings::decode(&m, &cfg.controller, period()),
            Err(Refusal::Gain(_))
        ));
        let mut m = s3.encode();
        m.reference_kind = 42;
        assert_eq!(
            Settings::decode(&m, &cfg.controller, period()),
            Err(Refusal::Malformed {
                field: "reference_kind"
            })
        );
    }

    #[test]
    fn status_names_the_configured_reference_and_the_active_gains() {
        let cfg = Config::paper();
        let s = Settings::from_config(&cfg)
            .apply(&Request::parse("gains k1.surge=4").expect("g"), period())
            .expect("ok")
            .expect("change");
        let mut st = StatusMsg::default();
        s.fill_status(&cfg.reference, &mut st);
        assert_eq!(st.reference_kind, ReferenceKind::Paper as u32);
        assert_eq!(st.settings_seq, 1);
        assert_eq!(st.k1[0], 4.0);
        assert_eq!(st.settings_law, cfg.controller.law.id());
    }

    #[test]
    fn summaries_read_as_the_grammar() {
        for text in ["mode estop", "law stsmc", "gains k1.surge=3 lambda=2"] {
            assert_eq!(Request::parse(text).expect(text).summary(), text);
        }
        let route = Request::Reference(ReferenceRequest::Route(square()));
        assert_eq!(
            route.summary(),
            "reference waypoints (4 points, arrival radius 0.3 m)"
        );
    }
}
