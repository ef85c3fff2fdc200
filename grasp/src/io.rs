//! GraspNet / AnyGrasp `GraspGroup` files: `.npy` arrays of shape `[N, 17]` (f32 or f64,
//! C order) and text files with one row of 17 whitespace- or comma-separated numbers per line
//! (`#` starts a comment). Written floats round-trip bit-exactly: `.npy` stores the f32 bits
//! (or their exact f64 widening), text uses Rust's shortest round-trip formatting.
//!
//! Every row is validated on read: 17 values, all finite, width/height/depth >= 0, a rotation
//! with orthonormal columns (max |R^T R - I| <= [`ORTHONORMAL_TOLERANCE`]) and det > 0, and an
//! integer object id. Errors name the file and the zero-based row.

use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

use glam::Mat3;
use npyz::WriterBuilder;
use thiserror::Error;

use crate::{GRASP_ROW_LEN, Grasp};

/// Largest accepted deviation of `R^T R` from the identity in a file's rotation.
pub const ORTHONORMAL_TOLERANCE: f32 = 1e-3;

/// Float type of a written `.npy` file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NpyFloat {
    /// `<f4` (what AnyGrasp writes).
    F32,
    /// `<f8`.
    F64,
}

/// A GraspGroup file could not be read or written.
#[derive(Debug, Error)]
pub enum GraspIoError {
    /// The file system refused.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not a `[N, 17]` float array / table.
    #[error("{path}: {problem}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// One row is invalid.
    #[error("{path}: row {row}: {problem}")]
    Row {
        /// The file.
        path: PathBuf,
        /// Zero-based row index (for text files: the index among data lines).
        row: usize,
        /// What is wrong.
        problem: String,
    },
}

/// Checks one row; `Err` says what is wrong.
pub fn validate_row(row: &[f32]) -> Result<Grasp, String> {
    if row.len() != GRASP_ROW_LEN {
        return Err(format!(
            "has {} values, a GraspGroup row has {GRASP_ROW_LEN}",
            row.len()
        ));
    }
    if let Some(i) = row.iter().position(|v| !v.is_finite()) {
        return Err(format!("value {i} is not finite ({})", row[i]));
    }
    for (i, name) in [(1, "width"), (2, "height"), (3, "depth")] {
        if row[i] < 0.0 {
            return Err(format!("{name} is negative ({})", row[i]));
        }
    }
    let id = row[16];
    if id.fract() != 0.0 {
        return Err(format!("object id {id} is not an integer"));
    }
    let fixed: [f32; GRASP_ROW_LEN] = std::array::from_fn(|i| row[i]);
    let grasp = Grasp::from_row(&fixed);
    let gram = grasp.rotation.transpose() * grasp.rotation - Mat3::IDENTITY;
    let deviation = gram
        .to_cols_array()
        .iter()
        .fold(0.0f32, |m, v| m.max(v.abs()));
    if deviation > ORTHONORMAL_TOLERANCE {
        return Err(format!(
            "rotation is not orthonormal (max |R^T R - I| = {deviation:.3e})"
        ));
    }
    if grasp.rotation.determinant() <= 0.0 {
        return Err("rotation is a reflection (det <= 0)".to_string());
    }
    Ok(grasp)
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> GraspIoError + '_ {
    move |source| GraspIoError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn rows_to_grasps(path: &Path, values: &[f32], row_len: usize) -> Result<Vec<Grasp>, GraspIoError> {
    values
        .chunks(row_len)
        .enumerate()
        .map(|(row, v)| {
            validate_row(v).map_err(|problem| GraspIoError::Row {
                path: path.to_path_buf(),
                row,
                problem,
            })
        })
        .collect()
}

/// Writes grasps as an `[N, 17]` `.npy` array.
pub fn write_npy(path: &Path, grasps: &[Grasp], dtype: NpyFloat) -> Result<(), GraspIoError> {
    let file = File::create(path).map_err(io_err(path))?;
    let mut out = BufWriter::new(file);
    let shape = [grasps.len() as u64, GRASP_ROW_LEN as u64];
    let values = grasps.iter().flat_map(|g| g.to_row());
    match dtype {
        NpyFloat::F32 => {
            let mut w = npyz::WriteOptions::<f32>::new()
                .default_dtype()
                .shape(&shape)
                .writer(&mut out)
                .begin_nd()
                .map_err(io_err(path))?;
            w.extend(values).map_err(io_err(path))?;
            w.finish().map_err(io_err(path))?;
        }
        NpyFloat::F64 => {
            let mut w = npyz::WriteOptions::<f64>::new()
                .default_dtype()
                .shape(&shape)
                .writer(&mut out)
                .begin_nd()
                .map_err(io_err(path))?;
            w.extend(values.map(f64::from)).map_err(io_err(path))?;
            w.finish().map_err(io_err(path))?;
        }
    }
    out.flush().map_err(io_err(path))
}

/// Reads an `[N, 17]` `.npy` array of f32 or f64 (f64 values are rounded to f32).
pub fn read_npy(path: &Path) -> Result<Vec<Grasp>, GraspIoError> {
    let format = |problem: String| GraspIoError::Format {
        path: path.to_path_buf(),
        problem,
    };
    let file = File::open(path).map_err(io_err(path))?;
    let npy = npyz::NpyFile::new(BufReader::new(file))
        .map_err(|e| format(format!("not a .npy file: {e}")))?;
    let shape = npy.shape().to_vec();
    if npy.order() != npyz::Order::C {
        return Err(format("Fortran-order arrays are not supported".into()));
    }
    let row_len = match shape.as_slice() {
        [_, cols] => *cols as usize,
        [n] if *n == 0 => GRASP_ROW_LEN,
        _ => return Err(format(format!("shape {shape:?} is not [N, 17]"))),
    };
    if row_len != GRASP_ROW_LEN {
        // Name the first row so the message matches the text reader's.
        return Err(GraspIoError::Row {
            path: path.to_path_buf(),
            row: 0,
            problem: format!(
                "has {row_len} values, a GraspGroup row has {GRASP_ROW_LEN} (shape {shape:?})"
            ),
        });
    }
    let descr = match npy.dtype() {
        npyz::DType::Plain(ty) => ty.to_string(),
        other => other.descr(),
    };
    let values: Vec<f32> = match descr.as_str() {
        "<f4" | ">f4" => npy.into_vec::<f32>(),
        "<f8" | ">f8" => npy
            .into_vec::<f64>()
            .map(|v| v.into_iter().map(|x| x as f32).collect()),
        other => return Err(format(format!("dtype {other} is not a 4- or 8-byte float"))),
    }
    .map_err(|e| format(format!("cannot read the data: {e}")))?;
    rows_to_grasps(path, &values, row_len)
}

/// Writes grasps as text, one row of 17 space-separated numbers per line.
pub fn write_text(path: &Path, grasps: &[Grasp]) -> Result<(), GraspIoError> {
    let file = File::create(path).map_err(io_err(path))?;
    let mut out = BufWriter::new(file);
    writeln!(
        out,
        "# GraspGroup: score width height depth r00 r01 r02 r10 r11 r12 r20 r21 r22 tx ty tz object_id"
    )
    .map_err(io_err(path))?;
    for g in grasps {
        let line: Vec<String> = g.to_row().iter().map(|v| format!("{v:?}")).collect();
        writeln!(out, "{}", line.join(" ")).map_err(io_err(path))?;
    }
    out.flush().map_err(io_err(path))
}

/// Reads a text GraspGroup (see the module docs).
pub fn read_text(path: &Path) -> Result<Vec<Grasp>, GraspIoError> {
    let file = File::open(path).map_err(io_err(path))?;
    let mut grasps = Vec::new();
    let mut row = 0;
    for line in BufReader::new(file).lines() {
        let line = line.map_err(io_err(path))?;
        let data = line.split('#').next().unwrap_or("").trim();
        if data.is_empty() {
            continue;
        }
        let row_err = |problem: String| GraspIoError::Row {
            path: path.to_path_buf(),
            row,
            problem,
        };
        let values = data
            .split(|c: char| c.is_whitespace() || c == ',')
            .filter(|s| !s.is_empty())
            .map(|s| s.parse::<f32>().map_err(|e| row_err(format!("{s:?}: {e}"))))
            .collect::<Result<Vec<f32>, _>>()?;
        grasps.push(validate_row(&values).map_err(row_err)?);
        row += 1;
    }
    Ok(grasps)
}

/// Reads a GraspGroup by extension: `.npy` as an array, anything else as text.
pub fn read_grasps(path: &Path) -> Result<Vec<Grasp>, GraspIoError> {
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("npy"))
    {
        read_npy(path)
    } else {
        read_text(path)
    }
}
