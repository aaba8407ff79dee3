//! The closed sets the store keeps, each a CHECK of the migrations: a flight's status, a
//! compensation set's status and source, an audit entry's action, an API key's role. Each is an enum that reads
//! and writes itself as the TEXT its CHECK allows (`sqlx::Type`), so that past the store no
//! code compares these as strings, and a value outside the set cannot be built.

/// An enum of TEXT values: `ALL`, `as_str`, `parse` and `Display`, with its `sqlx::Type`.
macro_rules! text_set {
    ($(#[$meta:meta])* $name:ident { $($(#[$vmeta:meta])* $variant:ident = $text:literal),+ $(,)? }) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
        pub enum $name {
            $($(#[$vmeta])* $variant),+
        }

        // TEXT on every backend (a derived `sqlx::Type` would be a named enum type on
        // PostgreSQL).
        super::text_column::stored_as_text!(
            $name,
            |v: &$name| v.as_str().to_string(),
            |s: &str| $name::parse(s).ok_or_else(|| super::text_column::UnknownName(s.to_string()))
        );

        impl $name {
            pub const ALL: [$name; [$($text),+].len()] = [$($name::$variant),+];

            /// Its stable wire and database name.
            pub fn as_str(self) -> &'static str {
                match self {
                    $($name::$variant => $text),+
                }
            }

            pub fn parse(s: &str) -> Option<$name> {
                $name::ALL.into_iter().find(|v| v.as_str() == s)
            }
        }

        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.as_str())
            }
        }
    };
}

text_set! {
    /// Where a flight is in its processing: `queued → processing → done | rejected | failed`.
    FlightStatus {
        Queued = "queued",
        Processing = "processing",
        Done = "done",
        Rejected = "rejected",
        Failed = "failed",
    }
}

text_set! {
    /// A compensation set's state; only `published` sets reach the units. A proposal is
    /// published or superseded (never published, replaced by a newer version); a published
    /// set is retired by the next publish or revoked.
    SetStatus {
        Proposed = "proposed",
        Published = "published",
        /// Formerly published, replaced by a newer published version.
        Retired = "retired",
        /// Never published, and no longer publishable: a newer version was published, or a
        /// newer fused proposal replaced it (`superseded_by` names which).
        Superseded = "superseded",
        Revoked = "revoked",
    }
}

text_set! {
    /// What a compensation set came from.
    SetSource {
        /// One flight's estimate.
        Flight = "flight",
        /// Values given by a maintenance engineer.
        Explicit = "explicit",
        /// The set before a revoked one, republished.
        Revoke = "revoke",
        /// A reset event's bench values.
        Reset = "reset",
        /// The fleet filter's fused state.
        Fused = "fused",
    }
}

text_set! {
    /// An API key's role (service.md route table): admin ⊃ maintenance ⊃ viewer; `unit`
    /// apart, bound to one serial (the nesting is the access layer's, `Role::includes`).
    Role {
        Admin = "admin",
        Maintenance = "maintenance",
        Viewer = "viewer",
        /// Bound to one serial: reads its own compensation, uploads its own logs.
        Unit = "unit",
    }
}

text_set! {
    /// What an audit entry records.
    AuditAction {
        Propose = "propose",
        RequestApproval = "request-approval",
        Approve = "approve",
        Publish = "publish",
        Revoke = "revoke",
        Reset = "reset",
        KeyCreate = "key-create",
        KeyRevoke = "key-revoke",
    }
}

text_set! {
    /// What a reset event (fleet.md) was: the unit recalibrated on a bench, or a sensor
    /// replaced.
    ResetKind {
        BenchCalibration = "bench_calibration",
        SensorReplaced = "sensor_replaced",
    }
}

// Two closed sets of the core are stored too: an alert's kind and a unit's sensor class, each
// as its name (their types know nothing of the database).
super::text_column::stored_as_text!(
    crate::fleet::alerts::AlertKind,
    |k: &crate::fleet::alerts::AlertKind| k.as_str().to_string(),
    |s: &str| crate::fleet::alerts::AlertKind::parse(s)
        .ok_or_else(|| super::text_column::UnknownName(s.to_string()))
);
super::text_column::stored_as_text!(
    crate::nav::sensor_class::SensorClass,
    |c: &crate::nav::sensor_class::SensorClass| c.name.to_string(),
    |s: &str| crate::nav::sensor_class::SensorClass::named(s)
        .ok_or_else(|| super::text_column::UnknownName(s.to_string()))
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_name_parses_back_to_its_value() {
        for s in FlightStatus::ALL {
            assert_eq!(FlightStatus::parse(s.as_str()), Some(s));
        }
        for s in SetStatus::ALL {
            assert_eq!(SetStatus::parse(s.as_str()), Some(s));
        }
        for s in SetSource::ALL {
            assert_eq!(SetSource::parse(s.as_str()), Some(s));
        }
        for a in AuditAction::ALL {
            assert_eq!(AuditAction::parse(a.as_str()), Some(a));
        }
        for r in Role::ALL {
            assert_eq!(Role::parse(r.as_str()), Some(r));
        }
        for k in ResetKind::ALL {
            assert_eq!(ResetKind::parse(k.as_str()), Some(k));
        }
        assert_eq!(FlightStatus::parse("Done"), None);
    }

    /// What `sqlx` writes for each value is its `as_str`, and that text reads back as the
    /// value: the derive's renaming and the names cannot drift apart.
    #[tokio::test]
    async fn each_value_is_its_name_in_the_database() {
        let pool = sqlx::SqlitePool::connect("sqlite::memory:").await.unwrap();
        macro_rules! check {
            ($set:ty) => {
                for v in <$set>::ALL {
                    let written: String = sqlx::query_scalar("SELECT ?")
                        .bind(v)
                        .fetch_one(&pool)
                        .await
                        .unwrap();
                    assert_eq!(written, v.as_str());
                    let read: $set = sqlx::query_scalar("SELECT ?")
                        .bind(v.as_str())
                        .fetch_one(&pool)
                        .await
                        .unwrap();
                    assert_eq!(read, v);
                }
            };
        }
        check!(FlightStatus);
        check!(SetStatus);
        check!(SetSource);
        check!(AuditAction);
        check!(Role);
        check!(ResetKind);
        check!(crate::fleet::alerts::AlertKind);
        let class: crate::nav::sensor_class::SensorClass =
            sqlx::query_scalar("SELECT 'intermediate'")
                .fetch_one(&pool)
                .await
                .unwrap();
        assert_eq!(class, crate::nav::sensor_class::INTERMEDIATE);
        let unknown =
            sqlx::query_scalar::<_, crate::nav::sensor_class::SensorClass>("SELECT 'tactical'")
                .fetch_one(&pool)
                .await;
        assert!(unknown.is_err());
    }
}
