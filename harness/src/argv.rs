//! The command line as UTF-8 strings: a non-UTF-8 argument (a path, a scene name, a
//! subcommand) is refused in one line naming it, instead of `std::env::args()`'s panic.

use std::ffi::OsString;

/// Converts `args` (the program first) to strings; the first argument that is not valid
/// UTF-8 gives the error line (without the `error: ` prefix). A non-UTF-8 program name is
/// replaced by `bench`.
pub fn utf8_args(args: impl IntoIterator<Item = OsString>) -> Result<Vec<String>, String> {
    args.into_iter()
        .enumerate()
        .map(|(i, a)| match a.into_string() {
            Ok(s) => Ok(s),
            Err(_) if i == 0 => Ok("bench".to_owned()),
            Err(a) => Err(format!(
                "argument {i} ({a:?}) is not valid UTF-8; bench takes UTF-8 names and paths only"
            )),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[cfg(unix)]
    fn a_non_utf8_argument_is_named() {
        use std::os::unix::ffi::OsStringExt as _;
        let args = [
            OsString::from("bench"),
            OsString::from("run"),
            OsString::from("--out"),
            OsString::from_vec(b"caf\xe9".to_vec()),
        ];
        let e = utf8_args(args).unwrap_err();
        assert_eq!(
            e,
            "argument 3 (\"caf\\xE9\") is not valid UTF-8; bench takes UTF-8 names and paths only"
        );
        assert_eq!(
            utf8_args([OsString::from("bench"), OsString::from("list")]).unwrap(),
            ["bench", "list"]
        );
    }
}
