//! `wire_enum!`: a `#[repr(u8)]` enum whose values travel as raw `u8` bytes.
//!
//! Each generated enum gets `as_u8`, `From<Enum> for u8`, `TryFrom<u8>` (rejecting unknown
//! bytes with [`UnknownDiscriminant`](crate::UnknownDiscriminant)) and `ALL`, the list of its
//! variants in discriminant order (for exhaustive tests).

macro_rules! wire_enum {
    (
        $(#[$meta:meta])*
        pub enum $name:ident {
            $( $(#[$vmeta:meta])* $variant:ident = $value:literal, )+
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[repr(u8)]
        pub enum $name {
            $( $(#[$vmeta])* $variant = $value, )+
        }

        impl $name {
            /// Every variant, in discriminant order.
            pub const ALL: &'static [Self] = &[$(Self::$variant),+];

            /// The byte this value travels as.
            #[inline]
            pub const fn as_u8(self) -> u8 {
                self as u8
            }
        }

        impl From<$name> for u8 {
            #[inline]
            fn from(value: $name) -> u8 {
                value as u8
            }
        }

        impl TryFrom<u8> for $name {
            type Error = $crate::UnknownDiscriminant;

            #[inline]
            fn try_from(byte: u8) -> Result<Self, Self::Error> {
                match byte {
                    $( $value => Ok(Self::$variant), )+
                    other => Err($crate::UnknownDiscriminant(other)),
                }
            }
        }
    };
}

pub(crate) use wire_enum;
