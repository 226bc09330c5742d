//! The host's deadlines in one table (as quinn-proto's `TimerTable`): each timer has a
//! slot, the next deadline is the earliest set slot, and an expired timer is taken
//! once, so a spurious or late [`super::Host::handle_timeout`] is a no-op.

use std::time::Instant;

/// What the host may be waiting for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Timer {
    /// The board's `start` after opening, or the hello's `ok`.
    Connect = 0,
    /// The `ok` of the oldest line in flight.
    Ok = 1,
    /// The `ok` that follows a `Resend` (nothing is sent until it came or this ran out).
    ResendOk = 2,
    /// The next temperature poll (M105) when the firmware does not autoreport.
    TemperaturePoll = 3,
}

impl Timer {
    /// Every timer, in the order [`super::Host::handle_timeout`] serves them.
    pub(super) const ALL: [Timer; 4] = [
        Timer::Connect,
        Timer::ResendOk,
        Timer::Ok,
        Timer::TemperaturePoll,
    ];
}

/// One deadline per [`Timer`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(super) struct TimerTable {
    data: [Option<Instant>; Timer::ALL.len()],
}

impl TimerTable {
    /// Sets (or moves) `timer` to fire at `at`.
    pub(super) fn set(&mut self, timer: Timer, at: Instant) {
        self.data[timer as usize] = Some(at);
    }

    /// Sets `timer` to `at`, or stops it with `None`.
    pub(super) fn set_or_stop(&mut self, timer: Timer, at: Option<Instant>) {
        self.data[timer as usize] = at;
    }

    /// Stops `timer`.
    pub(super) fn stop(&mut self, timer: Timer) {
        self.data[timer as usize] = None;
    }

    /// Whether `timer` is running.
    pub(super) fn is_set(&self, timer: Timer) -> bool {
        self.data[timer as usize].is_some()
    }

    /// When `timer` fires, if it runs.
    pub(super) fn get(&self, timer: Timer) -> Option<Instant> {
        self.data[timer as usize]
    }

    /// The earliest deadline of all.
    pub(super) fn next_timeout(&self) -> Option<Instant> {
        self.data.iter().flatten().min().copied()
    }

    /// Whether `timer` runs and its deadline has come by `now`.
    pub(super) fn is_expired(&self, timer: Timer, now: Instant) -> bool {
        self.get(timer).is_some_and(|at| now >= at)
    }

    /// Stops `timer` and says whether it had expired by `now` (a timer not yet due
    /// keeps running).
    pub(super) fn take_expired(&mut self, timer: Timer, now: Instant) -> bool {
        let expired = self.is_expired(timer, now);
        if expired {
            self.stop(timer);
        }
        expired
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn the_next_timeout_is_the_earliest_set_deadline_and_expiry_is_taken_once() {
        let t0 = Instant::now();
        let s = Duration::from_secs(1);
        let mut table = TimerTable::default();
        assert_eq!(table.next_timeout(), None);
        table.set(Timer::TemperaturePoll, t0 + 3 * s);
        table.set(Timer::Ok, t0 + 2 * s);
        table.set(Timer::Connect, t0 + 5 * s);
        assert_eq!(table.next_timeout(), Some(t0 + 2 * s));
        assert!(!table.take_expired(Timer::Ok, t0 + s));
        assert!(table.is_set(Timer::Ok), "a timer not yet due keeps running");
        assert!(table.take_expired(Timer::Ok, t0 + 2 * s));
        assert!(!table.take_expired(Timer::Ok, t0 + 2 * s), "taken once");
        assert_eq!(table.next_timeout(), Some(t0 + 3 * s));
        table.set_or_stop(Timer::TemperaturePoll, None);
        assert_eq!(table.next_timeout(), Some(t0 + 5 * s));
        table.stop(Timer::Connect);
        assert_eq!(table.next_timeout(), None);
    }

    #[test]
    fn every_timer_has_its_own_slot() {
        for (i, t) in Timer::ALL.iter().enumerate() {
            assert!(Timer::ALL[..i].iter().all(|u| *u as usize != *t as usize));
            assert!((*t as usize) < Timer::ALL.len());
        }
    }
}
