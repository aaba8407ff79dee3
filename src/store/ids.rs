//! Identifiers checked once, where they enter: a unit's serial, an aircraft's registration
//! and a work-order reference. Each is a newtype whose only constructor is its check, so that
//! past the boundary none can be blank or malformed; each reads and writes itself as TEXT
//! (`sqlx::Type`) and as a JSON string.
//!
//! Reading one back from the database checks it again: the database only holds values that
//! passed the check on the way in, and a value that does not is reported as corrupt rather
//! than carried on as if it were one.

use std::fmt;

/// Why a text is not the identifier it was meant to be.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct IdError(String);

/// The most characters of a work order (and of the names beside it in the audit trail).
pub const MAX_WORK_ORDER_CHARS: usize = 200;

/// A newtype over `String` with a check, `as_str`, `Display`, `Deref<Target = str>`, serde
/// and `sqlx::Type` as TEXT.
macro_rules! checked_text {
    ($(#[$meta:meta])* $name:ident, $check:path) => {
        $(#[$meta])*
        #[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
        pub struct $name(String);

        impl $name {
            /// The value of `text`, or why it is not one.
            pub fn parse(text: &str) -> Result<Self, IdError> {
                $check(text).map(Self)
            }

            pub fn as_str(&self) -> &str {
                &self.0
            }
        }

        impl std::ops::Deref for $name {
            type Target = str;
            fn deref(&self) -> &str {
                &self.0
            }
        }

        impl AsRef<str> for $name {
            fn as_ref(&self) -> &str {
                &self.0
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(&self.0)
            }
        }

        impl From<$name> for String {
            fn from(v: $name) -> String {
                v.0
            }
        }

        impl PartialEq<str> for $name {
            fn eq(&self, other: &str) -> bool {
                self.0 == other
            }
        }

        impl PartialEq<String> for $name {
            fn eq(&self, other: &String) -> bool {
                &self.0 == other
            }
        }

        /// Hashes and compares as its text, so that maps keyed by it are looked up by `&str`.
        impl std::borrow::Borrow<str> for $name {
            fn borrow(&self) -> &str {
                &self.0
            }
        }

        impl std::str::FromStr for $name {
            type Err = IdError;
            fn from_str(s: &str) -> Result<Self, IdError> {
                Self::parse(s)
            }
        }

        impl serde::Serialize for $name {
            fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                s.serialize_str(&self.0)
            }
        }

        impl<'de> serde::Deserialize<'de> for $name {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                let text = <std::borrow::Cow<'de, str>>::deserialize(d)?;
                Self::parse(&text).map_err(serde::de::Error::custom)
            }
        }

        super::text_column::stored_as_text!($name, |v: &$name| v.0.clone(), $name::parse);
    };
}

checked_text! {
    /// A unit's serial: 1–64 of `A–Z a–z 0–9 - _ .`, starting with a letter or digit (it
    /// appears in URLs and file names). Unique regardless of case.
    Serial, identifier_of
}

checked_text! {
    /// An aircraft's registration (e.g. `UR-PSA`), by the same rule as a serial.
    Registration, identifier_of
}

checked_text! {
    /// A work-order reference: trimmed, not blank, at most [`MAX_WORK_ORDER_CHARS`]
    /// characters (a change to what units apply is always traceable to one).
    WorkOrder, work_order_of
}

fn identifier_of(text: &str) -> Result<String, IdError> {
    if crate::log::header::is_identifier(text) {
        Ok(text.to_string())
    } else {
        Err(IdError(format!(
            "must be 1–64 of A–Z a–z 0–9 - _ ., starting with a letter or digit, found `{}`",
            crate::log::error::excerpt(text)
        )))
    }
}

fn work_order_of(text: &str) -> Result<String, IdError> {
    let w = text.trim();
    if w.is_empty() {
        Err(IdError("is blank".into()))
    } else if w.chars().count() > MAX_WORK_ORDER_CHARS {
        Err(IdError(format!(
            "is over {MAX_WORK_ORDER_CHARS} characters"
        )))
    } else {
        Ok(w.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_serial_is_an_identifier_and_nothing_else() {
        assert_eq!(Serial::parse("INU-0042").unwrap().as_str(), "INU-0042");
        for bad in ["", " INU", "INU 1", ".hidden", "-x", "a/b", &"A".repeat(65)] {
            assert!(Serial::parse(bad).is_err(), "{bad:?}");
        }
        assert!(Registration::parse("UR-PSA").is_ok());
        assert!(Registration::parse("UR PSA").is_err());
    }

    #[test]
    fn a_work_order_is_trimmed_and_never_blank() {
        assert_eq!(WorkOrder::parse("  WO-7 ").unwrap().as_str(), "WO-7");
        assert!(WorkOrder::parse(" \t ").is_err());
        assert!(WorkOrder::parse(&"w".repeat(MAX_WORK_ORDER_CHARS)).is_ok());
        assert!(WorkOrder::parse(&"w".repeat(MAX_WORK_ORDER_CHARS + 1)).is_err());
    }

    #[test]
    fn json_refuses_what_the_check_refuses() {
        let s: Serial = serde_json::from_str("\"SN-1\"").unwrap();
        assert_eq!(serde_json::to_string(&s).unwrap(), "\"SN-1\"");
        assert!(serde_json::from_str::<Serial>("\"SN 1\"").is_err());
        assert!(serde_json::from_str::<WorkOrder>("\"  \"").is_err());
    }

    /// What the database holds is the text; a stored value the check refuses reads as an
    /// error, not as a serial.
    #[tokio::test]
    async fn the_database_holds_the_text_and_reads_back_only_valid_values() {
        let pool = sqlx::SqlitePool::connect("sqlite::memory:").await.unwrap();
        let s = Serial::parse("SN-1").unwrap();
        let text: String = sqlx::query_scalar("SELECT ?")
            .bind(&s)
            .fetch_one(&pool)
            .await
            .unwrap();
        assert_eq!(text, "SN-1");
        let back: Serial = sqlx::query_scalar("SELECT 'SN-1'")
            .fetch_one(&pool)
            .await
            .unwrap();
        assert_eq!(back, s);
        let bad = sqlx::query_scalar::<_, Serial>("SELECT 'SN 1'")
            .fetch_one(&pool)
            .await;
        assert!(bad.is_err());
    }
}
