//! The CP's table of UAVs: where each one talks from, its latest observation (the step
//! protocol's [`ObservationTable`]: the newest by `(episode, step)`, a vehicle that restarted its
//! step counter followed) and how old it is, and its link statistics. Pure: time comes in as an
//! argument.

use std::net::SocketAddr;
use std::time::Duration;

use msg::ids::VehicleId;
use msg::onboard_to_ground::Observation;
use policy::step_protocol::{ObservationTable, Offer};

/// What the CP knows of one UAV.
#[derive(Debug, Clone, PartialEq)]
pub struct UavEntry {
    /// Where its datagrams come from (replies go there): latched by its first observation;
    /// another address takes over only after this one has been silent for [`ADDRESS_HOLD`] (a
    /// restarted onboard or a NAT's new mapping), so a stranger cannot redirect a vehicle's
    /// replies or speak for it while it flies ([`Fleet::accepts_from`]).
    pub address: SocketAddr,
    /// When the latest observation from [`Self::address`] arrived, taken or not.
    pub heard_at: Duration,
    /// When its latest observation ([`Fleet::observation`]) arrived.
    pub observed_at: Duration,
    /// Observations received.
    pub observations: u64,
    /// Coordination actions sent.
    pub actions_sent: u64,
    /// Gradients accepted (applied in the CP's next decision step).
    pub gradients: u64,
    /// Gradients dropped because their step had left the cache.
    pub gradients_late: u64,
    /// Steps skipped between observations of one episode (lost uploads).
    pub missed_steps: u64,
    /// Its latest low-level actions with the (episode, step) each was taken at, newest last,
    /// at most [`ACTION_HISTORY`] (MAAC only).
    pub actions: Vec<((u32, u32), Vec<f32>)>,
    /// How late its observations arrive after the first one of the same step (the step's
    /// start), ms.
    pub observation_lag_ms: Latency,
    /// Coordination action sent -> its gradient received, ms (downlink + the UAV's learner +
    /// uplink).
    pub gradient_rtt_ms: Latency,
    /// When the latest coordination actions were sent to it, newest last, at most
    /// [`SENT_HISTORY`].
    pub sent_at: Vec<((u32, u32), Duration)>,
}

/// How long a vehicle's latched address must be silent before another address may speak for it.
pub const ADDRESS_HOLD: Duration = Duration::from_secs(5);

/// Coordination actions whose send time is kept per UAV for the gradient round trip.
pub const SENT_HISTORY: usize = 16;

/// Running mean and maximum of a latency, ms.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Latency {
    /// Samples.
    pub count: u64,
    /// Sum of the samples, ms.
    pub sum_ms: f64,
    /// Largest sample, ms.
    pub max_ms: f64,
}

impl Latency {
    /// Adds a sample.
    pub fn record(&mut self, d: Duration) {
        let ms = d.as_secs_f64() * 1e3;
        self.count += 1;
        self.sum_ms += ms;
        self.max_ms = self.max_ms.max(ms);
    }

    /// The mean, ms (`None` without samples).
    pub fn mean_ms(&self) -> Option<f64> {
        (self.count > 0).then(|| self.sum_ms / self.count as f64)
    }
}

/// Low-level actions kept per UAV for the MAAC relay (uploads may overtake the step they serve).
pub const ACTION_HISTORY: usize = 4;

impl UavEntry {
    /// Records the UAV's action at `key`.
    pub fn record_action(&mut self, key: (u32, u32), action: Vec<f32>) {
        if self.actions.iter().any(|(k, _)| *k == key) {
            return;
        }
        if self.actions.len() == ACTION_HISTORY {
            self.actions.remove(0);
        }
        self.actions.push((key, action));
    }

    /// Records that its coordination action of `key` left at `now`.
    pub fn record_sent(&mut self, key: (u32, u32), now: Duration) {
        if self.sent_at.len() == SENT_HISTORY {
            self.sent_at.remove(0);
        }
        self.sent_at.push((key, now));
    }

    /// Records the arrival at `now` of its gradient for `key` (the round trip, when the action
    /// of `key` is still remembered).
    pub fn record_gradient(&mut self, key: (u32, u32), now: Duration) {
        if let Some((_, sent)) = self.sent_at.iter().find(|(k, _)| *k == key) {
            self.gradient_rtt_ms.record(now.saturating_sub(*sent));
        }
    }

    /// Its action at `key`, if it arrived.
    pub fn action_at(&self, key: (u32, u32)) -> Option<&[f32]> {
        self.actions
            .iter()
            .find(|(k, _)| *k == key)
            .map(|(_, a)| a.as_slice())
    }
}

impl UavEntry {
    /// Unique observations received per step elapsed (1.0 before anything is missed).
    pub fn delivery_ratio(&self) -> f64 {
        let expected = self.observations + self.missed_steps;
        if expected == 0 {
            1.0
        } else {
            self.observations as f64 / expected as f64
        }
    }
}

/// The table, indexed by vehicle: an entry for every UAV heard, and its latest observation.
#[derive(Debug, Clone)]
pub struct Fleet {
    entries: Vec<Option<UavEntry>>,
    observations: ObservationTable<Observation>,
}

impl Fleet {
    /// Room for `max_vehicles` UAVs.
    pub fn new(max_vehicles: usize) -> Self {
        Self {
            entries: vec![None; max_vehicles],
            observations: ObservationTable::new(max_vehicles),
        }
    }

    /// Whether a datagram of `vehicle` from `address` at `now` is the vehicle's: it is unknown
    /// yet, `address` is its latched one, or that one has been silent for [`ADDRESS_HOLD`].
    pub fn accepts_from(&self, vehicle: VehicleId, address: SocketAddr, now: Duration) -> bool {
        match self.get(vehicle) {
            None => true,
            Some(e) => e.address == address || now.saturating_sub(e.heard_at) >= ADDRESS_HOLD,
        }
    }

    /// Whether `address` is `vehicle`'s latched address (gradients and actions are taken only
    /// from a vehicle that observed from there).
    pub fn is_latched(&self, vehicle: VehicleId, address: SocketAddr) -> bool {
        self.get(vehicle).is_some_and(|e| e.address == address)
    }

    /// Records an observation from `address` (checked with [`Self::accepts_from`] first); `false`
    /// if the vehicle is beyond the table or the
    /// observation is not the newest ([`policy::step_protocol::Newest::offer`]: an older or
    /// duplicated delivery; a vehicle whose steps went back a few times in a row restarted, and
    /// is followed).
    pub fn observe(
        &mut self,
        address: SocketAddr,
        observation: &Observation,
        now: Duration,
    ) -> bool {
        let i = observation.vehicle.index();
        let (episode, step) = (observation.episode, observation.step);
        let last = self.last_step(observation.vehicle);
        let Some(slot) = self.entries.get_mut(i) else {
            return false;
        };
        // copied into the held observation's buffers when taken (no allocation per datagram)
        let offer = self
            .observations
            .offer_ref(i, (u64::from(episode), step), observation);
        if let Some(entry) = slot {
            entry.address = address;
            entry.heard_at = now;
        }
        let Some(offer) = offer.filter(|o| o.taken()) else {
            return false;
        };
        match slot {
            Some(entry) => {
                if let (Offer::Newer, Some((e, s))) = (offer, last)
                    && e == episode
                {
                    entry.missed_steps += u64::from(step.saturating_sub(s.saturating_add(1)));
                }
                entry.observations += 1;
                entry.observed_at = now;
            }
            None => {
                *slot = Some(UavEntry {
                    address,
                    heard_at: now,
                    observed_at: now,
                    observations: 1,
                    actions_sent: 0,
                    gradients: 0,
                    gradients_late: 0,
                    missed_steps: 0,
                    actions: Vec::new(),
                    observation_lag_ms: Latency::default(),
                    gradient_rtt_ms: Latency::default(),
                    sent_at: Vec::with_capacity(SENT_HISTORY),
                });
            }
        }
        true
    }

    /// The latest observation of `vehicle` (kept, and reused, while it is silent).
    pub fn observation(&self, vehicle: VehicleId) -> Option<&Observation> {
        self.observations.get(vehicle.index()).map(|(_, o)| o)
    }

    /// The `(episode, step)` of that observation.
    pub fn last_step(&self, vehicle: VehicleId) -> Option<(u32, u32)> {
        self.observation(vehicle).map(|o| (o.episode, o.step))
    }

    /// Every UAV heard so far with its latest observation, in vehicle order.
    pub fn observations(&self) -> impl Iterator<Item = (VehicleId, &Observation)> {
        self.observations
            .iter()
            .filter_map(|(i, _, o)| Some((VehicleId::new(i)?, o)))
    }

    /// The entry of `vehicle`.
    pub fn get(&self, vehicle: VehicleId) -> Option<&UavEntry> {
        self.entries.get(vehicle.index()).and_then(Option::as_ref)
    }

    /// The entry of `vehicle`, mutable.
    pub fn get_mut(&mut self, vehicle: VehicleId) -> Option<&mut UavEntry> {
        self.entries
            .get_mut(vehicle.index())
            .and_then(Option::as_mut)
    }

    /// Every UAV heard so far, with its id.
    pub fn known(&self) -> impl Iterator<Item = (VehicleId, &UavEntry)> {
        self.entries
            .iter()
            .enumerate()
            .filter_map(|(i, e)| Some((VehicleId::new(i)?, e.as_ref()?)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use msg::grid::PackedGrid;
    use msg::ids::Target;

    fn obs(vehicle: usize, step: u32) -> Observation {
        Observation {
            target: Target::cp(240),
            step,
            episode: 0,
            vehicle: VehicleId::new(vehicle).unwrap(),
            layout: 2,
            scalars: vec![0.0; 8],
            grid: PackedGrid::new(7, 3).unwrap(),
        }
    }

    #[test]
    fn keeps_the_newest_observation_and_counts_missed_steps() {
        let a: SocketAddr = "127.0.0.1:5000".parse().unwrap();
        let b: SocketAddr = "127.0.0.1:5001".parse().unwrap();
        let mut fleet = Fleet::new(10);
        assert!(fleet.observe(a, &obs(3, 0), Duration::from_secs(1)));
        assert!(fleet.observe(a, &obs(3, 1), Duration::from_secs(2)));
        assert!(
            !fleet.observe(a, &obs(3, 1), Duration::from_secs(2)),
            "duplicate"
        );
        assert!(
            fleet.observe(b, &obs(3, 4), Duration::from_secs(5)),
            "steps 2 and 3 lost"
        );
        let e = fleet.get(VehicleId::new(3).unwrap()).unwrap();
        assert_eq!(e.address, b, "the newest address wins");
        assert_eq!((e.observations, e.missed_steps), (3, 2));
        assert!((e.delivery_ratio() - 0.6).abs() < 1e-12);
        assert!(
            !fleet.observe(a, &obs(2, 0), Duration::ZERO)
                || fleet.get(VehicleId::new(2).unwrap()).is_some()
        );
        assert!(
            !Fleet::new(2).observe(a, &obs(5, 0), Duration::ZERO),
            "beyond max_vehicles"
        );
        assert_eq!(fleet.known().count(), 2);
        assert_eq!(
            fleet
                .observations()
                .map(|(v, o)| (v.index(), o.step))
                .collect::<Vec<_>>(),
            vec![(2, 0), (3, 4)]
        );
    }

    #[test]
    fn a_vehicle_that_restarts_its_step_counter_is_followed() {
        let a: SocketAddr = "127.0.0.1:5000".parse().unwrap();
        let v = VehicleId::new(1).unwrap();
        let mut fleet = Fleet::new(4);
        assert!(fleet.observe(a, &obs(1, 500), Duration::ZERO));
        // its onboard started again: steps from 0 in the same episode
        assert!(!fleet.observe(a, &obs(1, 0), Duration::ZERO));
        assert!(!fleet.observe(a, &obs(1, 1), Duration::ZERO));
        assert!(fleet.observe(a, &obs(1, 2), Duration::ZERO), "restarted");
        assert_eq!(fleet.last_step(v), Some((0, 2)));
        assert!(fleet.observe(a, &obs(1, 4), Duration::ZERO));
        let e = fleet.get(v).unwrap();
        assert_eq!((e.observations, e.missed_steps), (3, 1), "step 3 missed");
    }

    #[test]
    fn gradient_round_trips_are_measured_from_the_send_time() {
        let a: SocketAddr = "127.0.0.1:5000".parse().unwrap();
        let mut fleet = Fleet::new(4);
        fleet.observe(a, &obs(1, 0), Duration::ZERO);
        let e = fleet.get_mut(VehicleId::new(1).unwrap()).unwrap();
        for step in 0..20 {
            e.record_sent((0, step), Duration::from_millis(100 * u64::from(step)));
        }
        e.record_gradient((0, 19), Duration::from_millis(1930));
        e.record_gradient((0, 18), Duration::from_millis(1850));
        e.record_gradient((0, 1), Duration::from_millis(5000));
        assert_eq!(e.gradient_rtt_ms.count, 2, "step 1 is no longer remembered");
        assert!((e.gradient_rtt_ms.mean_ms().unwrap() - 40.0).abs() < 1e-9);
        assert!((e.gradient_rtt_ms.max_ms - 50.0).abs() < 1e-9);
        assert_eq!(Latency::default().mean_ms(), None);
    }
}
