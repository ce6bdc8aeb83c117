//! What turns (the rotor's [`Pattern`]) and what stands still in front of it ([`Grille`]), with
//! their command-line spellings and their true symmetry.

use serde::Serialize;

/// What is painted on the spinning disc, or what spins instead of a disc.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Pattern {
    /// Smooth coloured random texture with no symmetry.
    RandomTexture { seed: u64 },
    /// Grey, exactly `arms`-fold rotationally symmetric: textured arms like a fan's blades.
    Symmetric { arms: u32, seed: u64 },
    /// The `arms`-fold symmetric grey shape plus one coloured marker on the first arm. The
    /// marker changes colour but not luma, so the grey picture stays `arms`-fold symmetric and
    /// only colour tells the arms apart.
    Markers { arms: u32, seed: u64 },
    /// A fan or propeller: `blades` identical tapered blades on a small hub, and nothing else
    /// that moves: between the blades the static scene behind shows through. `marked` puts a
    /// red band on the first blade that differs in colour *and* luma, so it breaks the grey
    /// symmetry as well as the colour one.
    Fan {
        blades: u32,
        seed: u64,
        blade_width: BladeWidth,
        /// Blades blended at [`TRANSLUCENT_ALPHA`] over what is behind them.
        translucent: bool,
        marked: bool,
    },
    /// A spoked wheel: hub, `spokes` thin straight spokes, a rim and a uniform tyre; open
    /// between the spokes. `valve` puts a brass valve on the rim (colour and luma differ),
    /// which breaks both symmetries.
    Spokes { spokes: u32, seed: u64, valve: bool },
}

/// Angular width of a fan's blades.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BladeWidth {
    /// 30° (a household fan), or 30 % of the blade pitch when blades are crowded.
    Normal,
    /// 10° (a slim propeller), or 30 % of the blade pitch when blades are crowded.
    Thin,
}

impl BladeWidth {
    /// Full angular width at the widest point, radians. Capped at 30 % of the pitch so that
    /// blades, swept and widened, never reach their sector's edge (see `objects::fan_texel`).
    pub fn radians(self, blades: u32) -> f64 {
        let nominal = match self {
            Self::Normal => 30f64,
            Self::Thin => 10f64,
        };
        nominal
            .to_radians()
            .min(0.3 * std::f64::consts::TAU / blades as f64)
    }
}

/// Opacity of a translucent fan blade (in the 0.35–0.5 range of tinted plastic).
pub const TRANSLUCENT_ALPHA: f32 = 0.42;

/// Most blades of a fan: more would leave each too narrow to draw at small sizes.
pub const MAX_FAN_BLADES: u32 = 12;
/// Most spokes of a wheel (a bicycle wheel has 32 or 36).
pub const MAX_SPOKES: u32 = 36;

/// A static guard drawn opaque in front of the rotor, in the rotor's plane (so it tilts with
/// it), within the rotor's circle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Grille {
    /// `count` parallel round bars across the circle, along the disc plane's v axis.
    Bars { count: u32 },
    /// `count` concentric round wire rings between the hub and the rim.
    Rings { count: u32 },
}

/// Most bars or rings of a grille.
pub const MAX_GRILLE_COUNT: u32 = 32;

impl Grille {
    /// Parses `bars:N` or `rings:N`.
    pub fn parse(text: &str) -> Result<Self, String> {
        let usage = || format!("grille {text:?}: expected bars:N or rings:N");
        let (kind, count) = text.split_once(':').ok_or_else(usage)?;
        let count = count
            .trim()
            .parse::<u32>()
            .map_err(|_| format!("grille count {count:?} is not a whole number"))?;
        match kind {
            "bars" => Ok(Self::Bars { count }),
            "rings" => Ok(Self::Rings { count }),
            _ => Err(usage()),
        }
    }

    pub fn count(self) -> u32 {
        match self {
            Self::Bars { count } | Self::Rings { count } => count,
        }
    }
}

impl Pattern {
    /// Parses `texture`, `symmetric:K`, `markers:K`, `fan:K[:thin][:translucent][:marked]` or
    /// `spokes:K[:valve]` (modifiers in any order, each at most once).
    pub fn parse(text: &str, seed: u64) -> Result<Self, String> {
        let mut parts = text.split(':');
        let kind = parts.next().unwrap_or_default();
        let count = parts.next();
        let modifiers: Vec<&str> = parts.collect();
        if kind == "texture" && count.is_none() {
            return Ok(Self::RandomTexture { seed });
        }
        let count = parse_count(text, kind, count)?;
        match kind {
            "symmetric" | "markers" if !modifiers.is_empty() => {
                Err(format!("pattern {text:?}: {kind}:K takes no modifiers"))
            }
            "symmetric" => Ok(Self::Symmetric { arms: count, seed }),
            "markers" => Ok(Self::Markers { arms: count, seed }),
            "fan" => {
                let [thin, translucent, marked] =
                    parse_flags(text, &modifiers, ["thin", "translucent", "marked"])?;
                let blade_width = if thin {
                    BladeWidth::Thin
                } else {
                    BladeWidth::Normal
                };
                Ok(Self::Fan {
                    blades: count,
                    seed,
                    blade_width,
                    translucent,
                    marked,
                })
            }
            "spokes" => {
                let [valve] = parse_flags(text, &modifiers, ["valve"])?;
                Ok(Self::Spokes {
                    spokes: count,
                    seed,
                    valve,
                })
            }
            _ => Err(format!(
                "unknown pattern {text:?}: expected texture, symmetric:K, markers:K, \
                 fan:K[:thin][:translucent][:marked] or spokes:K[:valve]"
            )),
        }
    }

    /// Rotational symmetry of the moving part's grey (luma) picture: 1 = none.
    pub fn grey_symmetry_order(&self) -> u32 {
        match *self {
            Self::RandomTexture { .. } => 1,
            Self::Symmetric { arms, .. } | Self::Markers { arms, .. } => arms,
            Self::Fan { marked: true, .. } | Self::Spokes { valve: true, .. } => 1,
            Self::Fan { blades: k, .. } | Self::Spokes { spokes: k, .. } => k,
        }
    }

    /// Rotational symmetry of the moving part's full-colour picture: 1 = none.
    pub fn colour_symmetry_order(&self) -> u32 {
        match *self {
            Self::Markers { .. } => 1,
            _ => self.grey_symmetry_order(),
        }
    }

    /// Number of identical arms, blades or spokes, whether or not a mark tells them apart.
    pub fn arm_count(&self) -> Option<u32> {
        match *self {
            Self::RandomTexture { .. } => None,
            Self::Symmetric { arms, .. } | Self::Markers { arms, .. } => Some(arms),
            Self::Fan { blades: k, .. } | Self::Spokes { spokes: k, .. } => Some(k),
        }
    }

    /// Whether the rotor is an opaque disc (the static scene behind never shows through).
    pub fn is_opaque_disc(&self) -> bool {
        matches!(
            self,
            Self::RandomTexture { .. } | Self::Symmetric { .. } | Self::Markers { .. }
        )
    }

    pub(super) fn seed(&self) -> u64 {
        match *self {
            Self::RandomTexture { seed }
            | Self::Symmetric { seed, .. }
            | Self::Markers { seed, .. }
            | Self::Fan { seed, .. }
            | Self::Spokes { seed, .. } => seed,
        }
    }

    /// Largest count the pattern allows, for validation.
    pub(super) fn max_count(&self) -> u32 {
        match self {
            Self::Fan { .. } => MAX_FAN_BLADES,
            Self::Spokes { .. } => MAX_SPOKES,
            _ => 64,
        }
    }
}

fn parse_count(text: &str, kind: &str, count: Option<&str>) -> Result<u32, String> {
    let count =
        count.ok_or_else(|| format!("pattern {text:?} needs an arm count, e.g. {kind}:3"))?;
    count
        .trim()
        .parse::<u32>()
        .map_err(|_| format!("arm count {count:?} is not a whole number"))
}

/// Which of the `known` modifiers are present; unknown or repeated ones are errors.
fn parse_flags<const N: usize>(
    text: &str,
    modifiers: &[&str],
    known: [&str; N],
) -> Result<[bool; N], String> {
    let mut present = [false; N];
    for modifier in modifiers {
        let Some(i) = known.iter().position(|k| k == modifier) else {
            return Err(format!(
                "pattern {text:?}: unknown modifier {modifier:?} (expected one of {})",
                known.join(", ")
            ));
        };
        if std::mem::replace(&mut present[i], true) {
            return Err(format!("pattern {text:?}: {modifier} given twice"));
        }
    }
    Ok(present)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn old_patterns_parse_as_before() {
        assert_eq!(
            Pattern::parse("markers:4", 3),
            Ok(Pattern::Markers { arms: 4, seed: 3 })
        );
        assert_eq!(
            Pattern::parse("texture", 3),
            Ok(Pattern::RandomTexture { seed: 3 })
        );
        assert!(Pattern::parse("symmetric", 3).is_err());
        assert!(Pattern::parse("symmetric:3:thin", 3).is_err());
        assert!(Pattern::parse("stripes", 3).is_err());
    }

    #[test]
    fn fan_and_spoke_modifiers_parse_in_any_order() {
        assert_eq!(
            Pattern::parse("fan:3", 1),
            Ok(Pattern::Fan {
                blades: 3,
                seed: 1,
                blade_width: BladeWidth::Normal,
                translucent: false,
                marked: false
            })
        );
        assert_eq!(
            Pattern::parse("fan:2:marked:thin", 1),
            Ok(Pattern::Fan {
                blades: 2,
                seed: 1,
                blade_width: BladeWidth::Thin,
                translucent: false,
                marked: true
            })
        );
        assert!(Pattern::parse("fan:3:thin:thin", 1).is_err());
        assert!(Pattern::parse("fan:3:valve", 1).is_err());
        assert!(Pattern::parse("fan", 1).is_err());
        assert_eq!(
            Pattern::parse("spokes:5:valve", 1),
            Ok(Pattern::Spokes {
                spokes: 5,
                seed: 1,
                valve: true
            })
        );
        assert_eq!(Grille::parse("bars:6"), Ok(Grille::Bars { count: 6 }));
        assert_eq!(Grille::parse("rings:3"), Ok(Grille::Rings { count: 3 }));
        assert!(Grille::parse("mesh:3").is_err());
        assert!(Grille::parse("bars").is_err());
    }

    #[test]
    fn symmetry_orders_say_what_a_mark_breaks() {
        let fan = |marked| Pattern::Fan {
            blades: 4,
            seed: 1,
            blade_width: BladeWidth::Normal,
            translucent: true,
            marked,
        };
        assert_eq!(fan(false).grey_symmetry_order(), 4);
        assert_eq!(fan(false).colour_symmetry_order(), 4);
        assert_eq!(fan(true).grey_symmetry_order(), 1);
        assert_eq!(fan(true).colour_symmetry_order(), 1);
        let wheel = |valve| Pattern::Spokes {
            spokes: 5,
            seed: 1,
            valve,
        };
        assert_eq!(wheel(false).colour_symmetry_order(), 5);
        assert_eq!(wheel(true).grey_symmetry_order(), 1);
        let markers = Pattern::Markers { arms: 3, seed: 1 };
        assert_eq!(
            (
                markers.grey_symmetry_order(),
                markers.colour_symmetry_order()
            ),
            (3, 1)
        );
        assert!(BladeWidth::Normal.radians(12) < 0.31 * std::f64::consts::TAU / 12.0);
    }
}
