//! Status codes of gyro samples and star-tracker frames, as numbers (bus) and names (files).

use std::fmt;
use std::str::FromStr;

/// A status name or code that is not part of the contract.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UnknownStatus {
    /// Which status vocabulary was asked (`"gyro"` or `"star"`).
    pub kind: &'static str,
    /// The text or number that was not recognised.
    pub value: String,
}

impl fmt::Display for UnknownStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "unknown {} status `{}`", self.kind, self.value)
    }
}

impl std::error::Error for UnknownStatus {}

/// Generates the code/name conversions of a status enum so both vocabularies cannot drift.
macro_rules! status_enum {
    (
        $(#[$meta:meta])*
        $name:ident, $kind:literal {
            $( $(#[$vmeta:meta])* $variant:ident = $code:literal, $text:literal; )+
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[repr(u8)]
        pub enum $name {
            $( $(#[$vmeta])* $variant = $code, )+
        }

        impl $name {
            /// Every status, in code order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];

            /// The numeric code carried on the bus.
            pub const fn code(self) -> u8 {
                self as u8
            }

            /// The status with this numeric code.
            pub fn from_code(code: u8) -> Result<Self, UnknownStatus> {
                match code {
                    $( $code => Ok($name::$variant), )+
                    other => Err(UnknownStatus { kind: $kind, value: other.to_string() }),
                }
            }

            /// The lower-case name written in telemetry files.
            pub const fn name(self) -> &'static str {
                match self {
                    $( $name::$variant => $text, )+
                }
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.name())
            }
        }

        impl FromStr for $name {
            type Err = UnknownStatus;
            fn from_str(s: &str) -> Result<Self, Self::Err> {
                match s {
                    $( $text => Ok($name::$variant), )+
                    other => Err(UnknownStatus { kind: $kind, value: other.to_string() }),
                }
            }
        }
    };
}

status_enum! {
    /// Quality of one gyro sample (one angle increment over its interval).
    GyroStatus, "gyro" {
        /// The increment is a valid measurement.
        Valid = 0, "valid";
        /// The instrument flagged the increment as unusable (saturation, reset, parity error).
        Invalid = 1, "invalid";
    }
}

status_enum! {
    /// Quality of one star-tracker frame. A frame that is not `Valid` carries no attitude.
    ///
    /// A dropout (a frame that never arrives) has no status: it is the absence of a frame.
    StarStatus, "star" {
        /// The frame holds a measured attitude with its 1-sigma.
        Valid = 0, "valid";
        /// Too few identifiable stars in the field of view.
        NoStars = 1, "no_stars";
        /// The Sun is in or near the field of view (sun-blinding).
        Sun = 2, "sun";
        /// The Moon is in or near the field of view.
        Moon = 3, "moon";
    }
}

impl StarStatus {
    /// Whether the frame carries a usable attitude measurement.
    pub const fn is_valid(self) -> bool {
        matches!(self, StarStatus::Valid)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_and_names_round_trip() {
        for &s in StarStatus::ALL {
            assert_eq!(StarStatus::from_code(s.code()), Ok(s));
            assert_eq!(s.name().parse::<StarStatus>(), Ok(s));
        }
        for &s in GyroStatus::ALL {
            assert_eq!(GyroStatus::from_code(s.code()), Ok(s));
            assert_eq!(s.name().parse::<GyroStatus>(), Ok(s));
        }
    }

    #[test]
    fn unknown_values_are_named() {
        let e = StarStatus::from_code(9).unwrap_err();
        assert_eq!(e.to_string(), "unknown star status `9`");
        let e = "blinded".parse::<StarStatus>().unwrap_err();
        assert_eq!(e.to_string(), "unknown star status `blinded`");
    }
}
