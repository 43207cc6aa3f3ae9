//! The Rerun viewer layout, written as blueprint data with ids derived from each pane's
//! place in the layout (Rerun's blueprint builder draws random ids): the same layout gives
//! the same blueprint store, so two recordings of the same inputs differ only in what the
//! Rerun SDK itself randomises (row and chunk ids).

use rerun::blueprint::components::{
    ColumnShare, ContainerKind, IncludedContent, PanelState, QueryExpression, RootContainer,
    RowShare, TimelineName, ViewClass,
};
use rerun::external::re_log_types::BlueprintActivationCommand;
use rerun::external::re_sdk_types::blueprint::archetypes::{
    ContainerBlueprint, PanelBlueprint, TimePanelBlueprint, ViewBlueprint, ViewContents,
    ViewportBlueprint,
};
use rerun::{RecordingStream, RecordingStreamResult};

/// A pane of the layout: a container of panes, or a view.
pub enum Pane {
    Split {
        kind: ContainerKind,
        name: Option<String>,
        /// Row shares (vertical) or column shares (horizontal); empty: equal.
        shares: Vec<f32>,
        panes: Vec<Pane>,
    },
    View {
        /// Rerun's view class: `2D`, `TimeSeries`, `TextLog`.
        class: &'static str,
        name: String,
        origin: String,
        /// Query expressions (`+ /left/npg`).
        contents: Vec<String>,
    },
}

impl Pane {
    pub fn split(kind: ContainerKind, panes: Vec<Pane>) -> Self {
        Pane::Split {
            kind,
            name: None,
            shares: Vec::new(),
            panes,
        }
    }

    pub fn named(mut self, label: &str) -> Self {
        if let Pane::Split { name, .. } = &mut self {
            *name = Some(label.to_string());
        }
        self
    }

    pub fn with_shares(mut self, s: &[f32]) -> Self {
        if let Pane::Split { shares, .. } = &mut self {
            *shares = s.to_vec();
        }
        self
    }

    pub fn view(class: &'static str, name: &str, origin: &str, contents: Vec<String>) -> Self {
        Pane::View {
            class,
            name: name.to_string(),
            origin: origin.to_string(),
            contents,
        }
    }
}

/// A version-4-shaped UUID from a key (FNV-1a of the key, twice, salted, each mixed by
/// splitmix64's finaliser): stable, and distinct for distinct places in the layout.
fn uuid(key: &str) -> [u8; 16] {
    let h = |salt: &str| {
        let mut z = u64::from_str_radix(&felis_sim::params::fnv1a(&format!("{salt}{key}")), 16)
            .expect("fnv1a gives hex");
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58476d1ce4e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d049bb133111eb);
        z ^ (z >> 31)
    };
    let mut b = [0u8; 16];
    b[..8].copy_from_slice(&h("felis-blueprint-a/").to_be_bytes());
    b[8..].copy_from_slice(&h("felis-blueprint-b/").to_be_bytes());
    b[6] = (b[6] & 0x0f) | 0x40;
    b[8] = (b[8] & 0x3f) | 0x80;
    b
}

fn uuid_text(b: [u8; 16]) -> String {
    let hex: String = b.iter().map(|x| format!("{x:02x}")).collect();
    format!(
        "{}-{}-{}-{}-{}",
        &hex[0..8],
        &hex[8..12],
        &hex[12..16],
        &hex[16..20],
        &hex[20..32]
    )
}

/// Log a pane (children first) under `key`; returns its blueprint path.
fn log_pane(bp: &RecordingStream, pane: &Pane, key: &str) -> RecordingStreamResult<String> {
    let id = uuid_text(uuid(key));
    match pane {
        Pane::Split {
            kind,
            name,
            shares,
            panes,
        } => {
            let mut paths = Vec::new();
            for (i, p) in panes.iter().enumerate() {
                paths.push(log_pane(bp, p, &format!("{key}/{i}"))?);
            }
            let mut arch = ContainerBlueprint::new(*kind)
                .with_contents(paths.iter().map(|p| IncludedContent(p.as_str().into())));
            if let Some(n) = name {
                arch = arch.with_display_name(n.as_str());
            }
            if !shares.is_empty() {
                arch = match kind {
                    ContainerKind::Vertical => {
                        arch.with_row_shares(shares.iter().map(|&s| RowShare(s.into())))
                    }
                    _ => arch.with_col_shares(shares.iter().map(|&s| ColumnShare(s.into()))),
                };
            }
            let path = format!("container/{id}");
            bp.log(path.as_str(), &arch)?;
            Ok(path)
        }
        Pane::View {
            class,
            name,
            origin,
            contents,
        } => {
            let path = format!("view/{id}");
            bp.log(
                format!("{path}/ViewContents"),
                &ViewContents::new(contents.iter().map(|q| QueryExpression(q.as_str().into()))),
            )?;
            bp.log(
                path.as_str(),
                &ViewBlueprint::new(ViewClass((*class).into()))
                    .with_display_name(name.as_str())
                    .with_space_origin(origin.as_str()),
            )?;
            Ok(path)
        }
    }
}

/// Send the layout to `rec` as its active and default blueprint: `root` (a container),
/// the blueprint and selection panels collapsed, the time panel collapsed on `timeline`.
pub fn send(rec: &RecordingStream, root: &Pane, timeline: &str) -> RecordingStreamResult<()> {
    let app = rec
        .store_info()
        .map_or_else(|| "felis".into(), |i| i.application_id().clone());
    let (bp, storage) = rerun::RecordingStreamBuilder::new(app)
        .recording_id("felis-blueprint")
        .blueprint()
        .memory()?;
    // The viewer recognises blueprint data by this timeline.
    bp.set_time_sequence("blueprint", 0);
    log_pane(&bp, root, "root")?;
    bp.log(
        "viewport",
        &ViewportBlueprint::new().with_root_container(RootContainer(rerun::datatypes::Uuid {
            bytes: uuid("root"),
        })),
    )?;
    for panel in ["blueprint_panel", "selection_panel"] {
        bp.log(
            panel,
            &PanelBlueprint::new().with_state(PanelState::Collapsed),
        )?;
    }
    bp.log(
        "time_panel",
        &TimePanelBlueprint::new()
            .with_state(PanelState::Collapsed)
            .with_timeline(TimelineName(timeline.into())),
    )?;
    let msgs = storage.take();
    let blueprint_id = bp
        .store_info()
        .expect("a blueprint stream")
        .store_id
        .clone();
    rec.send_blueprint(
        msgs,
        BlueprintActivationCommand {
            blueprint_id,
            make_active: true,
            make_default: true,
        },
    );
    Ok(())
}
