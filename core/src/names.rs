//! Names that users type and files carry (method names, junction modes, scenario kinds), parsed once into
//! enums: [`named_enum!`](crate::named_enum) gives an enum its list of names, `Display`, `FromStr` and
//! serde by those names, so that a name is written in one place and a wrong one is an error that lists the
//! right ones.

/// A name that is not one of an enum's.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} {} (known: {})", crate::limits::shown(given), known.join(", "))]
pub struct UnknownName {
    /// What was named (`method`, `junction mode`, ...).
    pub what: &'static str,
    /// The name given.
    pub given: String,
    /// The names there are.
    pub known: &'static [&'static str],
}

/// An enum of [`named_enum!`](crate::named_enum): its names, for parsers that list them (`--help`).
pub trait Named: Copy + std::str::FromStr<Err = UnknownName> + 'static {
    /// Every variant's name, in declaration order.
    const NAMES: &'static [&'static str];
}

/// Defines an enum whose variants have names: `named_enum! { /// docs  pub enum Mode ("mode") { /// docs
/// A = "a", B = "b" } }` gives `Mode::ALL`, `Mode::NAMES`, `name()`, `Display`, `FromStr` (errors list the
/// names), [`Named`] and serde by name.
#[macro_export]
macro_rules! named_enum {
    (
        $(#[$meta:meta])*
        $vis:vis enum $name:ident ($what:literal) {
            $($(#[$variant_meta:meta])* $variant:ident = $text:literal),+ $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
        $vis enum $name {
            $($(#[$variant_meta])* $variant),+
        }

        impl $name {
            /// Every variant, in declaration order.
            pub const ALL: &'static [Self] = &[$(Self::$variant),+];
            /// Every variant's name, in declaration order.
            pub const NAMES: &'static [&'static str] = &[$($text),+];

            /// The name users type and files carry.
            pub fn name(self) -> &'static str {
                match self {
                    $(Self::$variant => $text),+
                }
            }
        }

        impl $crate::names::Named for $name {
            const NAMES: &'static [&'static str] = <$name>::NAMES;
        }

        impl ::std::fmt::Display for $name {
            fn fmt(&self, f: &mut ::std::fmt::Formatter<'_>) -> ::std::fmt::Result {
                f.pad(self.name())
            }
        }

        impl ::std::str::FromStr for $name {
            type Err = $crate::names::UnknownName;

            fn from_str(s: &str) -> ::std::result::Result<Self, Self::Err> {
                match s {
                    $($text => Ok(Self::$variant),)+
                    _ => Err($crate::names::UnknownName { what: $what, given: s.to_string(), known: Self::NAMES }),
                }
            }
        }

        impl $crate::names::serde::Serialize for $name {
            fn serialize<S: $crate::names::serde::Serializer>(&self, serializer: S) -> ::std::result::Result<S::Ok, S::Error> {
                serializer.serialize_str(self.name())
            }
        }

        impl<'de> $crate::names::serde::Deserialize<'de> for $name {
            fn deserialize<D: $crate::names::serde::Deserializer<'de>>(deserializer: D) -> ::std::result::Result<Self, D::Error> {
                let text = <::std::string::String as $crate::names::serde::Deserialize>::deserialize(deserializer)?;
                text.parse().map_err(<D::Error as $crate::names::serde::de::Error>::custom)
            }
        }
    };
}

#[doc(hidden)]
pub use serde;

#[cfg(test)]
mod tests {
    crate::named_enum! {
        /// A test enum.
        enum Colour ("colour") {
            /// Red.
            Red = "red",
            /// Dark blue.
            DarkBlue = "dark-blue",
        }
    }

    #[test]
    fn names_parse_print_and_serialise_both_ways() {
        assert_eq!("dark-blue".parse::<Colour>(), Ok(Colour::DarkBlue));
        assert_eq!(Colour::Red.to_string(), "red");
        assert_eq!(format!("{:<5}|", Colour::Red), "red  |", "Display pads like a str");
        assert_eq!(Colour::NAMES, &["red", "dark-blue"]);
        assert_eq!(Colour::ALL, &[Colour::Red, Colour::DarkBlue]);
        let error = "green".parse::<Colour>().unwrap_err().to_string();
        assert_eq!(error, "unknown colour `green` (known: red, dark-blue)");
        assert_eq!(serde_json::to_string(&Colour::DarkBlue).ok().as_deref(), Some("\"dark-blue\""));
        assert_eq!(serde_json::from_str::<Colour>("\"red\"").ok(), Some(Colour::Red));
        let bad = serde_json::from_str::<Colour>("\"green\"").unwrap_err().to_string();
        assert!(bad.contains("unknown colour `green`"), "{bad}");
    }
}
