//! When a unit's calibration is due (issue 16), pure: by policy, operating hours and/or days
//! since its last publish. This is not the signature's expiry, which is the freshness of the
//! feed and is renewed by the service while a set is served.

/// The due-date policy; each interval is optional, and with both the first reached counts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DuePolicy {
    /// Operating hours after a publish at which the next calibration is due.
    pub after_hours: Option<f64>,
    /// Days after a publish at which the next calibration is due.
    pub after_days: Option<f64>,
}

impl Default for DuePolicy {
    fn default() -> Self {
        Self {
            after_hours: None,
            after_days: Some(DEFAULT_DUE_AFTER_DAYS),
        }
    }
}

/// The default calendar interval [days].
pub const DEFAULT_DUE_AFTER_DAYS: f64 = 180.0;

/// "Due soon" within the last tenth of an interval.
pub const DUE_SOON_FRACTION: f64 = 0.1;

const DAY_MS: f64 = 86_400_000.0;

/// Where a unit stands; `as_str` is the stable wire name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum DueState {
    /// No set was ever published: nothing to be due against.
    NoSet,
    Current,
    DueSoon,
    Overdue,
}

impl DueState {
    pub const ALL: [DueState; 4] = [
        DueState::NoSet,
        DueState::Current,
        DueState::DueSoon,
        DueState::Overdue,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            DueState::NoSet => "no_set",
            DueState::Current => "current",
            DueState::DueSoon => "due_soon",
            DueState::Overdue => "overdue",
        }
    }

    pub fn parse(s: &str) -> Option<DueState> {
        DueState::ALL.into_iter().find(|d| d.as_str() == s)
    }
}

/// What the policy is applied to: the latest publish and the unit's hours.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DueFacts {
    pub published_at_ms: Option<i64>,
    /// Operating hours at the publish (its as-found record), if known.
    pub hours_at_publish: Option<f64>,
    /// Operating hours at the unit's last flight, if known.
    pub hours_now: Option<f64>,
}

/// A unit's due state and why.
#[derive(Clone, Debug, PartialEq)]
pub struct Due {
    pub state: DueState,
    /// When the calendar interval ends (Unix ms), under a days policy.
    pub due_at_ms: Option<i64>,
    /// Operating hours left (negative when past), under an hours policy with hours known.
    pub hours_left: Option<f64>,
    /// The smallest fraction of an interval left (negative when past): the worklist's order.
    pub fraction_left: Option<f64>,
    /// When the state began, when the clock decides it (Unix ms): the day the calendar
    /// interval entered its last tenth, or ended.
    pub since_ms: Option<i64>,
    pub reason: String,
}

/// The state from the fraction of an interval left.
fn state_of(fraction_left: f64) -> DueState {
    if fraction_left <= 0.0 {
        DueState::Overdue
    } else if fraction_left <= DUE_SOON_FRACTION {
        DueState::DueSoon
    } else {
        DueState::Current
    }
}

/// The unit's due state at `now_ms` under `policy`.
pub fn due(policy: &DuePolicy, facts: &DueFacts, now_ms: i64) -> Due {
    let Some(published) = facts.published_at_ms else {
        return Due {
            state: DueState::NoSet,
            due_at_ms: None,
            hours_left: None,
            fraction_left: None,
            since_ms: None,
            reason: "no compensation set was published yet".into(),
        };
    };
    let mut reasons = Vec::new();
    let mut worst: Option<f64> = None;
    let mut due_at_ms = None;
    let mut by_calendar: Option<(DueState, i64)> = None;
    if let Some(days) = policy.after_days.filter(|d| *d > 0.0) {
        let interval_ms = days * DAY_MS;
        let end = published as f64 + interval_ms;
        let left = (end - now_ms as f64) / interval_ms;
        worst = Some(worst.map_or(left, |w| w.min(left)));
        due_at_ms = Some(crate::nav::count::to_i64(end.round()));
        let began = match state_of(left) {
            DueState::Overdue => end,
            _ => end - DUE_SOON_FRACTION * interval_ms,
        };
        by_calendar = Some((state_of(left), crate::nav::count::to_i64(began.round())));
        reasons.push(format!(
            "{:.0} of {days:.0} days since the publish",
            ((now_ms - published) as f64 / DAY_MS).max(0.0)
        ));
    }
    let mut hours_left = None;
    if let (Some(h), Some(at), Some(now)) = (
        policy.after_hours.filter(|h| *h > 0.0),
        facts.hours_at_publish,
        facts.hours_now,
    ) {
        let used = (now - at).max(0.0);
        let left = (h - used) / h;
        worst = Some(worst.map_or(left, |w| w.min(left)));
        hours_left = Some(h - used);
        reasons.push(format!(
            "{used:.0} of {h:.0} operating hours since the publish"
        ));
    }
    let state = worst.map_or(DueState::Current, state_of);
    // The clock's instant only when the calendar, not the hours, decided the state.
    let since_ms = by_calendar
        .filter(|(s, _)| *s == state && state >= DueState::DueSoon)
        .map(|(_, t)| t);
    Due {
        state,
        due_at_ms,
        hours_left,
        fraction_left: worst,
        since_ms,
        reason: if reasons.is_empty() {
            "no due-date policy applies".into()
        } else {
            reasons.join("; ")
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DAY: i64 = 86_400_000;
    const T0: i64 = 1_800_000_000_000;

    fn facts(hours_at: f64, hours_now: f64) -> DueFacts {
        DueFacts {
            published_at_ms: Some(T0),
            hours_at_publish: Some(hours_at),
            hours_now: Some(hours_now),
        }
    }

    #[test]
    fn the_calendar_interval_makes_a_unit_due_soon_then_overdue() {
        let p = DuePolicy {
            after_hours: None,
            after_days: Some(100.0),
        };
        let f = facts(0.0, 0.0);
        assert_eq!(due(&p, &f, T0 + 10 * DAY).state, DueState::Current);
        let soon = due(&p, &f, T0 + 91 * DAY);
        assert_eq!(soon.state, DueState::DueSoon);
        assert_eq!(soon.since_ms, Some(T0 + 90 * DAY));
        let late = due(&p, &f, T0 + 101 * DAY);
        assert_eq!(late.state, DueState::Overdue);
        assert_eq!(late.due_at_ms, Some(T0 + 100 * DAY));
        assert_eq!(late.since_ms, Some(T0 + 100 * DAY));
        assert!(late.reason.contains("101 of 100 days"), "{}", late.reason);
    }

    #[test]
    fn operating_hours_count_and_the_first_interval_reached_decides() {
        let p = DuePolicy {
            after_hours: Some(1000.0),
            after_days: Some(365.0),
        };
        let d = due(&p, &facts(5000.0, 5950.0), T0 + 10 * DAY);
        assert_eq!(d.state, DueState::DueSoon, "{d:?}");
        assert_eq!(d.hours_left, Some(50.0));
        assert_eq!(d.since_ms, None, "hours, not the clock, made it due soon");
        let d = due(&p, &facts(5000.0, 6001.0), T0 + 10 * DAY);
        assert_eq!(d.state, DueState::Overdue);
        assert!((d.fraction_left.unwrap() + 0.001).abs() < 1e-12);
        // Hours unknown: the calendar alone.
        let d = due(
            &p,
            &DueFacts {
                hours_now: None,
                ..facts(0.0, 0.0)
            },
            T0 + 10 * DAY,
        );
        assert_eq!((d.state, d.hours_left), (DueState::Current, None));
    }

    #[test]
    fn without_a_set_or_a_policy_nothing_is_due() {
        let p = DuePolicy::default();
        assert_eq!(due(&p, &DueFacts::default(), T0).state, DueState::NoSet);
        let none = DuePolicy {
            after_hours: None,
            after_days: None,
        };
        assert_eq!(
            due(&none, &facts(0.0, 1e6), T0 + 10_000 * DAY).state,
            DueState::Current
        );
        for s in DueState::ALL {
            assert_eq!(DueState::parse(s.as_str()), Some(s));
        }
    }
}
