//! Traces and step tables as files (`felis run --trace`, `--steps`): named columns with
//! units, written as CSV or Parquet by the file's extension. Columns are the Rerun
//! traces' channels (`channels::CHANNELS`), so both outputs hold the same series.

use crate::channels::CHANNELS;
use anyhow::{bail, Context, Result};
use felis_sim::body::LEGS;
use felis_sim::Simulation;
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
    Text(Vec<String>),
}

/// Columns of equal length, and key-value metadata (Parquet only: CSV has no place for it).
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
            Data::Text(v) => v.len(),
        })
    }

    /// Write as CSV (`.csv`) or Parquet (`.parquet`, each field's unit in its metadata).
    pub fn write(&self, path: &std::path::Path) -> Result<()> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        match path.extension().and_then(|e| e.to_str()) {
            Some("csv") => self.write_csv(path),
            Some("parquet") => self.write_parquet(path),
            _ => bail!("{}: a table is a .csv or a .parquet file", path.display()),
        }
        .with_context(|| format!("writing {}", path.display()))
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
                    Data::Text(v) => v[r].clone(),
                })
                .collect();
            writeln!(w, "{}", cells.join(","))?;
        }
        w.flush()?;
        Ok(())
    }

    fn write_parquet(&self, path: &std::path::Path) -> Result<()> {
        use arrow_array::{ArrayRef, Float64Array, RecordBatch, StringArray, UInt64Array};
        use arrow_schema::{DataType, Field, Schema};
        let fields: Vec<Field> = self
            .columns
            .iter()
            .map(|c| {
                let ty = match c.data {
                    Data::F64(_) => DataType::Float64,
                    Data::U64(_) => DataType::UInt64,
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

/// The time series of a run, sampled at a rate of simulated time: time, step, Psi, the
/// support, every per-leg channel of `CHANNELS` (columns `LEG/PATH/LABEL`), and
/// optionally every neuron (`neuron/NAME`).
pub struct Trace {
    every_s: f64,
    next: f64,
    neurons: bool,
    table: Table,
}

impl Trace {
    pub fn new(sim: &Simulation, hz: f64, neurons: bool) -> Self {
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
        if neurons {
            for n in sim.neuron_names() {
                columns.push(f64s(format!("neuron/{n}"), ""));
            }
        }
        Trace {
            every_s: 1.0 / hz,
            next: 0.0,
            neurons,
            table: Table {
                columns,
                metadata: Vec::new(),
            },
        }
    }

    /// After a step: a row if one is due.
    pub fn sample(&mut self, sim: &Simulation) {
        if sim.time() + 1e-9 < self.next {
            return;
        }
        self.next += self.every_s;
        let o = sim.observe();
        let mut values = vec![o.t, o.psi, o.support.x, o.support_speed];
        for l in &o.legs {
            for c in &CHANNELS {
                values.extend((c.values)(l));
            }
        }
        if self.neurons {
            values.extend(&o.neurons);
        }
        let mut values = values.into_iter();
        for c in &mut self.table.columns {
            match &mut c.data {
                Data::U64(v) => v.push(o.step),
                Data::F64(v) => v.push(values.next().expect("a value per column")),
                Data::Text(_) => unreachable!("a trace has no text column"),
            }
        }
    }

    pub fn into_table(self) -> Table {
        self.table
    }
}

/// The steps of a run: one row per completed step of each leg, in order of start.
pub fn steps(sim: &Simulation) -> Table {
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
