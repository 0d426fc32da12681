//! Closed sets of named kinds (the laws, the event rules) written from one table each:
//! [`named_kinds!`] turns `Variant = "name"` lines into the enum, its `NAMES` and `ALL`,
//! parsing (whose error names the set), `Display` and serde as the name, so a name is
//! written once.

/// The enum `$Kind` from `Variant = "name"` lines, with
/// - `NAMES` and `ALL`: every name and every variant, in the table's order;
/// - `name()`, `Display`: the name as a scenario and the command line write it;
/// - `FromStr`: the name back; anything else is an error naming `$what` and the set;
/// - `Serialize`/`Deserialize` as the name (so a scenario's error is `FromStr`'s).
macro_rules! named_kinds {
    (
        $(#[$meta:meta])*
        $vis:vis enum $Kind:ident is $what:literal {
            $( $(#[$vmeta:meta])* $Variant:ident = $name:literal ),+ $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        $vis enum $Kind {
            $( $(#[$vmeta])* $Variant ),+
        }

        impl $Kind {
            /// Every name, as a scenario and the command line write it.
            pub const NAMES: [&'static str; [$($name),+].len()] = [$($name),+];
            /// Every variant, in the order of `NAMES`.
            pub const ALL: [$Kind; [$($name),+].len()] = [$($Kind::$Variant),+];

            /// The name, as a scenario and the command line write it.
            pub const fn name(self) -> &'static str {
                match self {
                    $( $Kind::$Variant => $name ),+
                }
            }
        }

        impl ::std::str::FromStr for $Kind {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, String> {
                match s {
                    $( $name => Ok($Kind::$Variant), )+
                    _ => Err(format!("'{s}' is not {}: one of {}", $what, Self::NAMES.join(", "))),
                }
            }
        }

        impl ::std::fmt::Display for $Kind {
            fn fmt(&self, f: &mut ::std::fmt::Formatter<'_>) -> ::std::fmt::Result {
                f.write_str(self.name())
            }
        }

        impl ::serde::Serialize for $Kind {
            fn serialize<S: ::serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                s.serialize_str(self.name())
            }
        }

        impl<'de> ::serde::Deserialize<'de> for $Kind {
            fn deserialize<D: ::serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                let name = <::std::borrow::Cow<'de, str> as ::serde::Deserialize>::deserialize(d)?;
                name.parse().map_err(::serde::de::Error::custom)
            }
        }
    };
}

pub(crate) use named_kinds;

#[cfg(test)]
mod tests {
    named_kinds! {
        /// Two kinds, for the test.
        enum Pair is "a pair member" {
            /// The first.
            One = "one",
            Two = "two-words",
        }
    }

    #[test]
    fn a_table_names_parses_and_serialises_each_kind_once() {
        assert_eq!(Pair::NAMES, ["one", "two-words"]);
        assert_eq!(Pair::ALL, [Pair::One, Pair::Two]);
        #[derive(Debug, PartialEq, serde::Serialize, serde::Deserialize)]
        struct File {
            kind: Pair,
        }
        for kind in Pair::ALL {
            assert_eq!(kind.to_string().parse::<Pair>(), Ok(kind));
            let written = toml::to_string(&File { kind }).unwrap();
            assert_eq!(written.trim(), format!("kind = \"{}\"", kind.name()));
            assert_eq!(toml::from_str::<File>(&written).unwrap(), File { kind });
        }
        assert_eq!("Two".parse::<Pair>(), Err("'Two' is not a pair member: one of one, two-words".to_string()));
        let err = toml::from_str::<File>("kind = \"three\"").unwrap_err().to_string();
        assert!(err.contains("'three' is not a pair member: one of one, two-words"), "{err}");
    }
}
