//! Your own recordings as a data file: arrays in, a checked `.npz` (or `.bin`) out, read
//! back equal.
//!
//! `cargo run -p nullspace-data --example your_arrays`

use nullspace_data::{read, write, Dataset, Matrix, Stack};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let n = 4;
    let x = Matrix::new(n, 2, (0..2 * n).map(|i| i as f64 * 0.1).collect())?;
    let u = Matrix::new(n, 2, (0..2 * n).map(|i| (i as f64).sin()).collect())?;
    let jacobian = Stack::new(n, 1, 2, (0..2 * n).map(|i| (i % 2) as f64).collect())?;
    let mut data = Dataset::new(x, u, jacobian)?;
    data.group = Some(vec![0, 0, 1, 1]);
    data.t = Some(vec![0.0, 0.01, 0.02, 0.03]);
    let dir = std::env::temp_dir();
    for name in ["nullspace-example.npz", "nullspace-example.bin"] {
        let path = dir.join(name);
        write(&path, &data)?;
        assert_eq!(read(&path)?, data);
        println!("wrote and read back {}", path.display());
    }
    // A mistake is an error that names the array.
    data.t = Some(vec![0.0]);
    match write(&dir.join("nullspace-bad.npz"), &data) {
        Err(err) => println!("refused: {err}"),
        Ok(()) => return Err("a `t` of the wrong length was written".into()),
    }
    Ok(())
}
