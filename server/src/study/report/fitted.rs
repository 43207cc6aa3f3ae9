//! What the search that made each shipped set fitted: a finding that bears on a fitted
//! term is no evidence for the model.

use super::findings::Finding;

/// How each shipped set was searched. A set made by `felis tune` names its shipped space,
/// whose objective's nonzero weights are what it fitted (`swing_floor` and `aep_floor`
/// stand for `steps` with `step_quality`: swing >= 0.12 s, AEP >= +2 cm); `tuned`, made
/// before `felis tune`, lists its terms by hand. docs/tuning.md and each set's search
/// report.
enum Search {
    Space(&'static str),
    Before(&'static str, &'static [&'static str]),
}

const SEARCHES: &[(&str, Search)] = &[
    (
        "tuned",
        Search::Before(
            "an evolution strategy before felis tune, docs/tuning.md",
            &[
                "alternation",
                "speed",
                "monotonic",
                "clearance",
                "swing_floor",
                "aep_floor",
            ],
        ),
    ),
    ("spec-tuned-s1", Search::Space("space")),
    ("spec-tuned-w1", Search::Space("space-walk")),
    ("physio-p1", Search::Space("space-physio")),
    ("physio-p3", Search::Space("space-physio3")),
    ("physio-p9", Search::Space("space-physio9")),
    ("physio-p10", Search::Space("space-physio10")),
];

impl Search {
    /// Where the set came from, and the objective terms it fitted.
    fn fitted(&self) -> (String, Vec<&'static str>) {
        match self {
            Search::Before(by, terms) => (by.to_string(), terms.to_vec()),
            Search::Space(name) => {
                let space = crate::tuning::tune::Space::load(Some(name))
                    .expect("every shipped space loads (a unit test of tune.rs)");
                let o = &space.objective;
                let mut terms: Vec<&str> = o
                    .weights
                    .named()
                    .filter(|(_, w)| *w > 0.0)
                    .map(|(n, _)| n)
                    .collect();
                if o.step_quality && terms.contains(&"steps") {
                    terms.extend(["swing_floor", "aep_floor"]);
                }
                (space.origin, terms)
            }
        }
    }
}

/// What each shipped set's search fitted, for results.md.
pub(crate) fn search_objectives_text() -> String {
    let sets: Vec<String> = SEARCHES
        .iter()
        .map(|(set, search)| {
            let (origin, terms) = search.fitted();
            format!("`{set}` ({origin}): {}", terms.join(", "))
        })
        .collect();
    format!(
        "The last column reads the objective of the search that made the set: a finding it bears on is fitted, not evidence for the model. What each shipped set's search fitted: {}. So the cat comparisons are fitted for `spec-tuned-s1` and `spec-tuned-w1` (their spaces weigh `cat`), the toe's swing height for `physio-p3`, `physio-p9` and `physio-p10` (`swing_height`), and for every set the toe's time on the ground in the flexor phase, which sets the lift-off (`clearance`; `physio-p10`'s search also weighs the lift-off itself, `lift_off`); the searches of `physio-p9` and `physio-p10` also weigh the fibres' operating range (`operating_length`) and the meaning of the NPG's hip sensors (`sensor_meaning`), two acceptance checks that are neither cat data nor a trend of the study; no search of the `physio` sets weighs the study's trends or cat data. The searches that made no shipped set weigh the objective of server/tune/space-physio2.json too, `swing_height` included: the relaxation study's (docs/relaxation/*.json, docs/relaxation.md) and the fourth to eighth physiological searches (server/tune/space-physio4.json, space-physio5.json, space-physio6.json, space-physio7.json and space-physio8.json, which also weigh `clearance` and `psi_steps` more, the fifth to seventh their Psi steps at 4 phases of the cycle and the eighth at 12, the sixth and seventh the fibres' operating range, the seventh the meaning of the NPG's hip sensors); `physio-p10`'s, the tenth (server/tune/space-physio10.json), is the ninth's objective from `physio-p9` with the lift-off after the switch to F weighed for itself and its Psi steps at 16 phases, stopped after 10 of its 30 generations; the first search on the cat's leg (server/tune/space-catleg1.json) weighs the tenth's objective on a lighter protocol, made no shipped set and was stopped after 19 generations (docs/cat-leg.md); the second (server/tune/space-catleg2.json) weighs the first's objective with the fall 50 times heavier, on cat-leg-cal with its afferents' calibration free, and made no shipped set either; the third (server/tune/space-catleg3.json) weighs the second's objective and frees the same values on cat-leg-load (the load sensor on f_Gas), was stopped after 94 of its 100 generations and made no shipped set either; the fourth (server/tune/space-floor1.json) weighs the tenth's objective, on a lighter protocol, on floor-p10 (physio-p10 with the force-length floor alone), was stopped after 24 of its 50 generations and made no shipped set either; the fifth (server/tune/space-tendons1.json) weighs the fourth's objective on floor-tendons (the floor, series-elastic tendons and the PEP sensor relative to IP's neutral length, from the fourth's point), was stopped after 24 of its 50 generations and made no shipped set either; a set from any of them has its toe's swing height and lift-off fitted.\n",
        sets.join("; ")
    )
}

/// Whether a finding was fitted by the search that made `set`, or emerged (held out).
pub fn basis(set: &str, f: &Finding) -> String {
    fitted_by(set, f.bears_on)
}

/// Whether the search that made `set` fitted any of the objective terms `bears_on`.
pub(super) fn fitted_by(set: &str, bears_on: &[&str]) -> String {
    let Some((_, search)) = SEARCHES.iter().find(|(n, _)| *n == set) else {
        return "unknown (no record of the search that made this set)".into();
    };
    let (_, terms) = search.fitted();
    let fitted: Vec<&str> = bears_on
        .iter()
        .copied()
        .filter(|p| terms.contains(p))
        .collect();
    if fitted.is_empty() {
        "emergent (held out)".into()
    } else {
        format!("fitted ({})", fitted.join(", "))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use felis_sim::ParamSet;

    /// What a set fitted is read from its search space's objective: its nonzero weights,
    /// and the step-quality floors where the space keeps `step_quality`.
    #[test]
    fn a_set_fitted_what_its_space_weighs() {
        assert_eq!(fitted_by("physio-p10", &["lift_off"]), "fitted (lift_off)");
        assert_eq!(
            fitted_by("physio-p9", &["lift_off", "cat"]),
            "emergent (held out)"
        );
        assert_eq!(
            fitted_by("spec-tuned-s1", &["swing_floor", "cat"]),
            "fitted (swing_floor, cat)"
        );
        assert_eq!(
            fitted_by("physio-p1", &["swing_floor"]),
            "emergent (held out)"
        );
        assert_eq!(fitted_by("tuned", &["aep_floor"]), "fitted (aep_floor)");
        assert!(fitted_by("nonesuch", &["speed"]).starts_with("unknown"));
        // The space named for a set is the one its search export names.
        for (set, search) in SEARCHES {
            let (origin, terms) = search.fitted();
            assert!(terms.contains(&"speed"), "{set}: {terms:?}");
            if let Search::Space(name) = search {
                assert_eq!(origin, format!("server/tune/{name}.json"));
                let file = format!("{}/../docs/searches/{set}.json", env!("CARGO_MANIFEST_DIR"));
                let desc = ParamSet::from_json(&std::fs::read_to_string(file).unwrap())
                    .unwrap()
                    .description;
                assert!(desc.contains(&format!("tune/{name}.json")), "{set}: {desc}");
            }
        }
    }
}
