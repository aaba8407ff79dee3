//! The one way a value type of the store is a TEXT column: [`stored_as_text!`].

/// `sqlx::Type`, `Encode` and `Decode` (for any database whose TEXT is a `String`) for a type
/// stored as text: written as `$write(&value) -> String`, read through
/// `$read(&str) -> Result<Self, E>` (a text it refuses is a decode error, never a value).
macro_rules! stored_as_text {
    ($name:ty, $write:expr, $read:expr) => {
        impl<DB: sqlx::Database> sqlx::Type<DB> for $name
        where
            String: sqlx::Type<DB>,
        {
            fn type_info() -> DB::TypeInfo {
                <String as sqlx::Type<DB>>::type_info()
            }
            fn compatible(ty: &DB::TypeInfo) -> bool {
                <String as sqlx::Type<DB>>::compatible(ty)
            }
        }

        impl<'q, DB: sqlx::Database> sqlx::Encode<'q, DB> for $name
        where
            String: sqlx::Encode<'q, DB>,
        {
            fn encode_by_ref(
                &self,
                buf: &mut <DB as sqlx::Database>::ArgumentBuffer,
            ) -> Result<sqlx::encode::IsNull, sqlx::error::BoxDynError> {
                let text: String = $write(self);
                <String as sqlx::Encode<'q, DB>>::encode(text, buf)
            }
        }

        impl<'r, DB: sqlx::Database> sqlx::Decode<'r, DB> for $name
        where
            &'r str: sqlx::Decode<'r, DB>,
        {
            fn decode(
                value: <DB as sqlx::Database>::ValueRef<'r>,
            ) -> Result<Self, sqlx::error::BoxDynError> {
                let text = <&'r str as sqlx::Decode<'r, DB>>::decode(value)?;
                Ok($read(text)?)
            }
        }

        impl $crate::store::text_column::StoredText for $name {
            fn to_stored(&self) -> String {
                $write(self)
            }
            fn from_stored(text: &str) -> Result<Self, sqlx::error::BoxDynError> {
                Ok($read(text)?)
            }
        }
    };
}

pub(crate) use stored_as_text;

/// A value type's stored text both ways, as its column's `Encode` and `Decode` are: for the
/// rows of `recal_pg_sql`, whose statements read and write plain text.
pub trait StoredText: Sized {
    fn to_stored(&self) -> String;
    fn from_stored(text: &str) -> Result<Self, sqlx::error::BoxDynError>;
}

/// A stored text read as `T`; one it refuses says which column and value.
pub(crate) fn read<T: StoredText>(column: &str, text: &str) -> Result<T, super::StoreError> {
    T::from_stored(text).map_err(|e| {
        super::StoreError::Corrupt(format!(
            "stored {column} `{}`: {e}",
            crate::log::error::excerpt(text)
        ))
    })
}

/// As [`read`], for a column that may be NULL.
pub(crate) fn read_opt<T: StoredText>(
    column: &str,
    text: Option<&str>,
) -> Result<Option<T>, super::StoreError> {
    text.map(|t| read(column, t)).transpose()
}

/// A stored name outside the closed set its column holds.
#[derive(Debug, thiserror::Error)]
#[error("`{0}` is not one of the names this column holds")]
pub struct UnknownName(pub String);
