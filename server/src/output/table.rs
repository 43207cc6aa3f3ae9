//! Traces and step tables as files (`felis run --trace`, `--steps`): named columns with
//! units, written as CSV or Parquet by the file's extension. Columns are the Rerun
//! traces' channels (`channels::CHANNELS`), so both outputs hold the same series.

use crate::output::channels::{neuron_groups, neuron_name, Every, Neurons, Tracing, CHANNELS};
use anyhow::{bail, Context, Result};
use felis_sim::Simulation;
use felis_sim::LEGS;
use std::sync::Arc;

/// One column: its name, unit ("" for a pure number) and values.
pub struct Column {
    pub name: String,
    pub unit: &'static str,
    pub data: Data,
}

pub enum Data {
    F64(Vec<f64>),
    U64(Vec<u64>),
    Bool(Vec<bool>),
    Text(Vec<String>),
}

/// Columns of equal length, and key-value metadata: in a Parquet file's schema, and for a
/// CSV file in its sidecar `FILE.csv.json` with each column's unit (CSV has no place).
#[derive(Default)]
pub struct Table {
    pub columns: Vec<Column>,
    pub metadata: Vec<(String, String)>,
}

impl Table {
    pub fn rows(&self) -> usize {
        self.columns.first().map_or(0, |c| match &c.data {
            Data::F64(v) => v.len(),
            Data::U64(v) => v.len(),
            Data::Bool(v) => v.len(),
            Data::Text(v) => v.len(),
        })
    }

    /// The CSV's sidecar: each column's name and unit, and the metadata (the provenance
    /// as JSON, not as a string of it).
    fn sidecar(&self) -> serde_json::Value {
        let columns: Vec<serde_json::Value> = self
            .columns
            .iter()
            .map(|c| serde_json::json!({"name": c.name, "unit": c.unit}))
            .collect();
        let metadata: serde_json::Map<String, serde_json::Value> = self
            .metadata
            .iter()
            .map(|(k, v)| {
                let v = serde_json::from_str(v).unwrap_or_else(|_| v.clone().into());
                (k.clone(), v)
            })
            .collect();
        serde_json::json!({"columns": columns, "metadata": metadata})
    }

    /// Write as CSV (`.csv`, with its sidecar) or Parquet (`.parquet`, each field's unit
    /// in its metadata).
    pub fn write(&self, path: &std::path::Path) -> Result<()> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        let csv = match path.extension().and_then(|e| e.to_str()) {
            Some("csv") => true,
            Some("parquet") => false,
            _ => bail!("{}: a table is a .csv or a .parquet file", path.display()),
        };
        let write = |tmp: &std::path::Path| {
            if csv {
                self.write_csv(tmp)
            } else {
                self.write_parquet(tmp)
            }
        };
        crate::output::write_whole(path, write)
            .with_context(|| format!("writing {}", path.display()))?;
        if csv {
            let side = sidecar_path(path);
            let text = serde_json::to_string_pretty(&self.sidecar())?;
            crate::output::write_whole(&side, |tmp| Ok(std::fs::write(tmp, text)?))
                .with_context(|| format!("writing {}", side.display()))?;
        }
        Ok(())
    }

    fn write_csv(&self, path: &std::path::Path) -> Result<()> {
        use std::io::Write;
        let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
        let names: Vec<&str> = self.columns.iter().map(|c| c.name.as_str()).collect();
        writeln!(w, "{}", names.join(","))?;
        for r in 0..self.rows() {
            let cells: Vec<String> = self
                .columns
                .iter()
                .map(|c| match &c.data {
                    // Shortest text that reads back to the same number.
                    Data::F64(v) => format!("{}", v[r]),
                    Data::U64(v) => v[r].to_string(),
                    Data::Bool(v) => v[r].to_string(),
                    Data::Text(v) => v[r].clone(),
                })
                .collect();
            writeln!(w, "{}", cells.join(","))?;
        }
        w.flush()?;
        Ok(())
    }

    fn write_parquet(&self, path: &std::path::Path) -> Result<()> {
        use arrow_array::{
            ArrayRef, BooleanArray, Float64Array, RecordBatch, StringArray, UInt64Array,
        };
        use arrow_schema::{DataType, Field, Schema};
        let fields: Vec<Field> = self
            .columns
            .iter()
            .map(|c| {
                let ty = match c.data {
                    Data::F64(_) => DataType::Float64,
                    Data::U64(_) => DataType::UInt64,
                    Data::Bool(_) => DataType::Boolean,
                    Data::Text(_) => DataType::Utf8,
                };
                Field::new(&c.name, ty, false).with_metadata(
                    [("unit".to_string(), c.unit.to_string())]
                        .into_iter()
                        .collect(),
                )
            })
            .collect();
        let arrays: Vec<ArrayRef> = self
            .columns
            .iter()
            .map(|c| -> ArrayRef {
                match &c.data {
                    Data::F64(v) => Arc::new(Float64Array::from(v.clone())),
                    Data::U64(v) => Arc::new(UInt64Array::from(v.clone())),
                    Data::Bool(v) => Arc::new(BooleanArray::from(v.clone())),
                    Data::Text(v) => Arc::new(StringArray::from(v.clone())),
                }
            })
            .collect();
        let schema = Arc::new(Schema::new_with_metadata(
            fields,
            self.metadata.iter().cloned().collect(),
        ));
        let batch = RecordBatch::try_new(schema.clone(), arrays)?;
        let mut w =
            parquet::arrow::ArrowWriter::try_new(std::fs::File::create(path)?, schema, None)?;
        w.write(&batch)?;
        w.close()?;
        Ok(())
    }
}

/// The sidecar of a CSV table: `FILE.csv.json` beside `FILE.csv`.
pub fn sidecar_path(csv: &std::path::Path) -> std::path::PathBuf {
    let mut name = csv.file_name().unwrap_or_default().to_os_string();
    name.push(".json");
    csv.with_file_name(name)
}

/// The time series of a run, sampled at a rate of simulated time from t = 0: time, step,
/// Psi, the support, every per-leg channel of `CHANNELS` (columns `LEG/PATH/LABEL`), and
/// the traced neurons (`neuron/NAME`).
pub struct Trace {
    every: Every,
    /// Indices of the traced neurons, in column order.
    neurons: Vec<usize>,
    table: Table,
}

/// The trace table's columns, empty: time, step, Psi, the support, every per-leg channel
/// (`LEG/PATH/LABEL`) and a column per neuron named (`neuron/NAME`).
fn trace_columns(neurons: &[String]) -> Vec<Column> {
    let f64s = |name: String, unit| Column {
        name,
        unit,
        data: Data::F64(Vec::new()),
    };
    let mut columns = vec![
        f64s("t".into(), "s"),
        Column {
            name: "step".into(),
            unit: "",
            data: Data::U64(Vec::new()),
        },
        f64s("psi".into(), ""),
        f64s("support_x".into(), "m"),
        f64s("support_speed".into(), "m/s"),
    ];
    for leg in LEGS {
        for c in &CHANNELS {
            for label in c.labels {
                columns.push(f64s(format!("{leg}/{}/{label}", c.path), c.unit));
            }
        }
    }
    for n in neurons {
        columns.push(f64s(format!("neuron/{n}"), ""));
    }
    columns
}

impl Trace {
    /// At `tracing`'s rate, with its neurons in the order of `channels::neuron_groups`
    /// (a recording's).
    pub fn new(sim: &Simulation, tracing: Tracing) -> Self {
        let names = sim.neuron_names();
        let groups = neuron_groups(names, tracing.neurons == Neurons::All);
        let neurons: Vec<usize> = groups.iter().flat_map(|g| g.indices.clone()).collect();
        let named: Vec<String> = neurons.iter().map(|&i| names[i].clone()).collect();
        Trace {
            every: Every::new(tracing.hz),
            neurons,
            table: Table {
                columns: trace_columns(&named),
                metadata: Vec::new(),
            },
        }
    }

    /// After a step: a row if one is due.
    pub fn sample(&mut self, sim: &Simulation) {
        if !self.every.due(sim.time()) {
            return;
        }
        let o = sim.observe();
        let mut values = vec![o.t, o.psi, o.support.x, o.support_speed];
        for l in &o.legs {
            for c in &CHANNELS {
                values.extend((c.values)(l));
            }
        }
        values.extend(self.neurons.iter().map(|&i| o.neurons[i]));
        let mut values = values.into_iter();
        for c in &mut self.table.columns {
            match &mut c.data {
                Data::U64(v) => v.push(o.step),
                Data::F64(v) => v.push(values.next().expect("a value per column")),
                Data::Bool(_) | Data::Text(_) => unreachable!("a trace has only numbers"),
            }
        }
    }

    pub fn into_table(self) -> Table {
        self.table
    }
}

/// The steps of a run: one row per completed step of each leg, in order of start; those
/// that started before `warmup_s` are marked `warmup` (the run's figures leave them out).
pub fn steps(sim: &Simulation, warmup_s: f64) -> Table {
    let g = sim.gait();
    let mut rows: Vec<(usize, felis_sim::Step)> = (0..2)
        .flat_map(|l| g.steps(l).iter().map(move |s| (l, *s)))
        .collect();
    rows.sort_by(|a, b| a.1.t_start.total_cmp(&b.1.t_start).then(a.0.cmp(&b.0)));
    let col = |name: &str, unit, f: &dyn Fn(&(usize, felis_sim::Step)) -> f64| Column {
        name: name.into(),
        unit,
        data: Data::F64(rows.iter().map(f).collect()),
    };
    Table {
        metadata: Vec::new(),
        columns: vec![
            Column {
                name: "leg".into(),
                unit: "",
                data: Data::Text(rows.iter().map(|r| LEGS[r.0].to_string()).collect()),
            },
            col("t_start", "s", &|r| r.1.t_start),
            Column {
                name: "warmup".into(),
                unit: "",
                // The rule of `Gait::summary`: a step counts if it starts at or after t0.
                data: Data::Bool(rows.iter().map(|r| r.1.t_start < warmup_s).collect()),
            },
            col("stance", "s", &|r| r.1.figures.stance_s),
            col("swing", "s", &|r| r.1.figures.swing_s),
            col("period", "s", &|r| r.1.figures.period_s),
            col("duty", "", &|r| r.1.figures.duty),
            col("aep", "m", &|r| r.1.figures.aep_m),
            col("pep", "m", &|r| r.1.figures.pep_m),
            col("lift_delay", "s", &|r| r.1.figures.lift_delay_s),
            col("clearance", "m", &|r| r.1.figures.clearance_m),
            // The support's mean speed over the step.
            col("speed", "m/s", &|r| {
                g.speed(r.1.t_start, r.1.t_start + r.1.figures.period_s)
            }),
        ],
    }
}

type Engine = rerun::dataframe::QueryEngine<rerun::dataframe::StorageEngine>;
/// A trace column's source in a recording: its entity and the index in its scalars.
type Source = (String, usize);

/// An `.rrd` file read once (`felis export`): its recording's store, queried for the traces
/// and for the properties that say what made it.
pub struct Recording {
    path: std::path::PathBuf,
    engine: Engine,
}

impl Recording {
    pub fn open(path: &std::path::Path) -> Result<Self> {
        use rerun::dataframe::{ChunkStoreConfig, QueryEngine, StoreKind};
        let engine = QueryEngine::from_rrd_filepath(&ChunkStoreConfig::DEFAULT, path)
            .with_context(|| format!("reading {}", path.display()))?
            .into_iter()
            .find(|(id, _)| id.kind() == StoreKind::Recording)
            .map(|(_, e)| e)
            .ok_or_else(|| anyhow::anyhow!("{}: no recording in the file", path.display()))?;
        Ok(Self {
            path: path.to_path_buf(),
            engine,
        })
    }

    /// The recording's traces as the trace table: one row per step it logged traces at
    /// (its trace rate), the columns of `felis run --trace` with the same values
    /// (`rerun_log` logs the same `CHANNELS`), `t` to the nanosecond of its `sim_time`, and
    /// a column per neuron it traced.
    pub fn traces(&self) -> Result<Table> {
        use arrow_array::cast::AsArray;
        use arrow_array::types::{DurationNanosecondType, Float64Type, Int64Type};
        use arrow_array::Array;
        let (path, engine) = (self.path.as_path(), &self.engine);
        let at = |e: String| anyhow::anyhow!("{}: {e}", path.display());
        let (neurons, sources) = trace_sources(engine)?;
        let mut table = Table {
            columns: trace_columns(&neurons),
            metadata: Vec::new(),
        };
        let handle = trace_query(engine, &sources);
        let (t_col, step_col, cols) = trace_positions(&handle, &sources).map_err(at)?;
        // The first step that lacks a channel, and which: a file whose last writes failed (a
        // full disk) ends in such steps, and the table stops before them; a gap followed by
        // whole steps again is an error.
        let mut cut: Option<(i64, String)> = None;
        for batch in handle.into_batch_iter() {
            let ts = batch.column(t_col).as_primitive::<DurationNanosecondType>();
            let steps = batch.column(step_col).as_primitive::<Int64Type>();
            'rows: for row in 0..batch.num_rows() {
                let mut values = Vec::with_capacity(cols.len());
                for (&c, (e, k)) in cols.iter().zip(&sources) {
                    let list = batch.column(c).as_list::<i32>();
                    if list.is_null(row) {
                        cut.get_or_insert((steps.value(row), e.clone()));
                        continue 'rows;
                    }
                    let v = list.value(row);
                    let v = v.as_primitive::<Float64Type>();
                    if *k >= v.len() {
                        return Err(at(format!("{e} has {} values, not {}", v.len(), k + 1)));
                    }
                    values.push(v.value(*k));
                }
                if let Some((step, e)) = &cut {
                    return Err(at(format!(
                        "step {step} has no {e}, but step {} is whole",
                        steps.value(row)
                    )));
                }
                let mut values = values.into_iter();
                for (i, col) in table.columns.iter_mut().enumerate() {
                    match (&mut col.data, i) {
                        (Data::F64(v), 0) => v.push(ts.value(row) as f64 * 1e-9),
                        (Data::U64(v), _) => v.push(steps.value(row) as u64),
                        (Data::F64(v), _) => v.push(values.next().expect("a value per column")),
                        (Data::Bool(_) | Data::Text(_), _) => {
                            unreachable!("a trace has only numbers")
                        }
                    }
                }
            }
        }
        if let Some((step, e)) = cut {
            table
                .metadata
                .push(("felis.cut_at_step".into(), step.to_string()));
            eprintln!(
                "felis: {}: from step {step} on the recording lacks {e} (its last writes failed); the table ends before it",
                path.display()
            );
        }
        Ok(table)
    }

    /// A text property (`rerun_log::describe_recording`): `field` of the
    /// `__properties/ENTITY` entity, as `params`' `name` and `hash`.
    pub fn property(&self, entity: &str, field: &str) -> Result<String> {
        use arrow_array::cast::AsArray;
        use arrow_array::Array;
        use rerun::dataframe::external::re_chunk_store::ColumnDescriptor;
        use rerun::dataframe::{EntityPath, QueryExpression, ViewContentsSelector};
        let (path, engine) = (self.path.as_path(), &self.engine);
        let missing = || anyhow::anyhow!("{}: no property {entity}.{field}", path.display());
        let contents = [(
            EntityPath::parse_forgiving(&format!("__properties/{entity}")),
            None,
        )];
        // No index: the static data alone, one row.
        let mut handle = engine.query(QueryExpression {
            view_contents: Some(ViewContentsSelector(contents.into_iter().collect())),
            ..Default::default()
        });
        let column = handle
            .selected_contents()
            .iter()
            .find_map(|(i, d)| match d {
                ColumnDescriptor::Component(c) if c.component.as_str().ends_with(field) => Some(*i),
                _ => None,
            })
            .ok_or_else(missing)?;
        let row = handle.next_row().ok_or_else(missing)?;
        let list = row[column].as_list::<i32>();
        if list.is_empty() || list.is_null(0) {
            return Err(missing());
        }
        let v = list.value(0);
        let v = v.as_string::<i32>();
        Ok(v.value(0).to_string())
    }
}

/// Where each trace column after `t` and `step` comes from in a recording, (entity, index
/// in its scalars), and the names of the neurons it traced.
fn trace_sources(engine: &Engine) -> Result<(Vec<String>, Vec<Source>)> {
    let mut sources: Vec<Source> = vec![
        ("drive/psi".into(), 0),
        ("drive/support_x".into(), 0),
        ("drive/speed".into(), 0),
    ];
    for leg in LEGS {
        for c in &CHANNELS {
            sources.extend((0..c.labels.len()).map(|i| (format!("{leg}/{}", c.path), i)));
        }
    }
    // Neuron groups: the LEG/MODULE entities that are not channels, their series named
    // statically, in the order of `channels::neuron_groups`.
    let channel_paths: Vec<String> = sources.iter().map(|s| s.0.clone()).collect();
    let all = "/**".parse().expect("a valid filter");
    let mut groups: Vec<String> = engine
        .iter_entity_paths_sorted(&all)
        .map(|p| p.to_string().trim_start_matches('/').to_string())
        .filter(|p| {
            LEGS.iter().any(|l| p.starts_with(&format!("{l}/")))
                && !channel_paths.contains(p)
                && !p.ends_with("/gait")
        })
        .collect();
    groups.sort();
    let mut neurons = Vec::new();
    for p in &groups {
        for (i, name) in series_names(engine, p)?.into_iter().enumerate() {
            neurons.push(neuron_name(p, &name));
            sources.push((p.clone(), i));
        }
    }
    Ok((neurons, sources))
}

/// The recording's scalars of every source entity, a row per traced step.
fn trace_query(
    engine: &Engine,
    sources: &[Source],
) -> rerun::dataframe::QueryHandle<rerun::dataframe::StorageEngine> {
    use rerun::dataframe::{EntityPath, QueryExpression, ViewContentsSelector};
    let mut entities: Vec<&String> = sources.iter().map(|s| &s.0).collect();
    entities.dedup();
    let contents = entities
        .into_iter()
        .map(|e| {
            let components = [rerun::ComponentIdentifier::from("Scalars:scalars")];
            (
                EntityPath::parse_forgiving(e),
                Some(components.into_iter().collect()),
            )
        })
        .collect();
    engine.query(QueryExpression {
        view_contents: Some(ViewContentsSelector(contents)),
        filtered_index: Some("step".into()),
        ..Default::default()
    })
}

/// Which output column of the query holds `sim_time`, `step` and each source's scalars.
fn trace_positions(
    handle: &rerun::dataframe::QueryHandle<rerun::dataframe::StorageEngine>,
    sources: &[Source],
) -> Result<(usize, usize, Vec<usize>), String> {
    use rerun::dataframe::external::re_chunk_store::ColumnDescriptor;
    let (mut t_col, mut step_col) = (None, None);
    let mut entity_col = std::collections::HashMap::new();
    for (i, d) in handle.selected_contents() {
        match d {
            ColumnDescriptor::Time(t) if t.timeline_name() == "sim_time" => t_col = Some(*i),
            ColumnDescriptor::Time(t) if t.timeline_name() == "step" => step_col = Some(*i),
            ColumnDescriptor::Component(c) => {
                let e = c.entity_path.to_string();
                entity_col.insert(e.trim_start_matches('/').to_string(), *i);
            }
            _ => {}
        }
    }
    let (Some(t_col), Some(step_col)) = (t_col, step_col) else {
        return Err("not a Felis recording (no sim_time and step timelines)".into());
    };
    let cols = sources
        .iter()
        .map(|(e, _)| {
            entity_col
                .get(e)
                .copied()
                .ok_or_else(|| format!("the recording has no trace {e}"))
        })
        .collect::<Result<_, _>>()?;
    Ok((t_col, step_col, cols))
}

/// The static series names of a plotted entity (`SeriesLines:names`), as logged by
/// `rerun_log::styled`.
fn series_names(engine: &Engine, entity: &str) -> Result<Vec<String>> {
    use arrow_array::cast::AsArray;
    use arrow_array::Array;
    use rerun::dataframe::{EntityPath, QueryExpression, ViewContentsSelector};
    let names = rerun::ComponentIdentifier::from("SeriesLines:names");
    let components = [names, rerun::ComponentIdentifier::from("Scalars:scalars")];
    let contents = [(
        EntityPath::parse_forgiving(entity),
        Some(components.into_iter().collect()),
    )];
    let mut handle = engine.query(QueryExpression {
        view_contents: Some(ViewContentsSelector(contents.into_iter().collect())),
        filtered_index: Some("step".into()),
        ..Default::default()
    });
    let column = handle
        .selected_contents()
        .iter()
        .find_map(|(i, d)| match d {
            rerun::dataframe::external::re_chunk_store::ColumnDescriptor::Component(c)
                if c.component == names =>
            {
                Some(*i)
            }
            _ => None,
        });
    let (Some(column), Some(row)) = (column, handle.next_row()) else {
        bail!("the recording's {entity} has no series names");
    };
    let list = row[column].as_list::<i32>();
    if list.is_empty() || list.is_null(0) {
        bail!("the recording's {entity} has no series names");
    }
    let v = list.value(0);
    let v = v.as_string::<i32>();
    Ok((0..v.len()).map(|i| v.value(i).to_string()).collect())
}
