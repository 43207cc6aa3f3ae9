//! The body's vocabulary as types: legs, joints, links, muscles and synergies, each with
//! the names the files, the API and the dashboard use (its serde names), its position in
//! the per-leg arrays, and `parse` for a name from outside; and the bodies a push acts on.
//! A name is resolved once, where it enters; inside, the types travel.

/// One enum of the vocabulary: its variants with their names, the names as a constant
/// array (labels, in array order), `ALL`, `index`, `name` and `parse`.
macro_rules! vocabulary {
    ($(#[$doc:meta])* $name:ident, $names:ident: $($variant:ident = $text:literal),+ $(,)?) => {
        $(#[$doc])*
        #[derive(
            Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash,
            serde::Serialize, serde::Deserialize,
        )]
        pub enum $name {
            $(#[serde(rename = $text)] $variant),+
        }

        #[doc = concat!("The names of [`", stringify!($name), "`], in the order of the per-leg arrays.")]
        pub const $names: [&str; [$($text),+].len()] = [$($text),+];

        impl $name {
            pub const ALL: [$name; $names.len()] = [$($name::$variant),+];

            /// Position in the per-leg arrays.
            pub fn index(self) -> usize {
                self as usize
            }

            pub fn name(self) -> &'static str {
                $names[self.index()]
            }

            pub fn parse(s: &str) -> Option<Self> {
                Self::ALL.into_iter().find(|x| x.name() == s)
            }
        }
    };
}

vocabulary!(
    /// A hind leg.
    Leg, LEGS: Left = "left", Right = "right"
);
vocabulary!(
    /// A joint of a leg, proximal to distal.
    Joint, JOINTS: Hip = "hip", Knee = "knee", Ankle = "ankle"
);
vocabulary!(
    /// A link of a leg, proximal to distal.
    Link, LINKS: Thigh = "thigh", Shank = "shank", Foot = "foot"
);
vocabulary!(
    /// The seven muscles of a leg (musculoskeletal.md section 3), in the order used
    /// everywhere.
    Muscle, MUSCLES: IP = "IP", AB = "AB", PB = "PB", VL = "VL", Gas = "Gas", TA = "TA", Sol = "Sol"
);
vocabulary!(
    /// The MOSS synergies (section 3 of the paper): lift-off, swing, touch-down, stance.
    Synergy, SYNERGIES: LO = "LO", SW = "SW", TD = "TD", ST = "ST"
);

// The macro derives the enums' traits, so the default is written out.
#[allow(clippy::derivable_impls)]
impl Default for Leg {
    fn default() -> Self {
        Leg::Left
    }
}

/// A body a push can act on, resolved once from its name (`support`, `spine`, `pelvis`,
/// `<leg>/<link>`, as `sim::BODY_NAMES` lists them).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BodyPart {
    Support,
    Spine,
    Pelvis,
    Link { leg: Leg, link: Link },
}

impl BodyPart {
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "support" => Some(BodyPart::Support),
            "spine" => Some(BodyPart::Spine),
            "pelvis" => Some(BodyPart::Pelvis),
            _ => {
                let (leg, link) = name.split_once('/')?;
                Some(BodyPart::Link {
                    leg: Leg::parse(leg)?,
                    link: Link::parse(link)?,
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_match_serde() {
        for m in Muscle::ALL {
            assert_eq!(Muscle::parse(m.name()), Some(m));
            assert_eq!(serde_json::to_value(m).unwrap(), m.name());
            assert_eq!(MUSCLES[m.index()], m.name());
        }
        assert_eq!(MUSCLES, ["IP", "AB", "PB", "VL", "Gas", "TA", "Sol"]);
        assert_eq!(SYNERGIES, ["LO", "SW", "TD", "ST"]);
        assert_eq!(Leg::parse("right"), Some(Leg::Right));
        assert_eq!(Joint::parse("knee").map(Joint::index), Some(1));
        assert_eq!(Link::parse("toe"), None);
        let leg: Leg = serde_json::from_str("\"left\"").unwrap();
        assert_eq!(leg, Leg::default());
        assert!(serde_json::from_str::<Muscle>("\"XX\"").is_err());
        assert_eq!(
            BodyPart::parse("right/shank"),
            Some(BodyPart::Link {
                leg: Leg::Right,
                link: Link::Shank
            })
        );
    }
}
