//! How grindmc opens what it finds in a results folder: a file there is
//! trusted no more than user input. It is read only when it is a regular
//! file and not a symbolic link (a link to `/dev/zero`, a FIFO or a device
//! would make a read never end), and text files only up to a size bound.
//! Files grindmc writes are created new and renamed into place
//! ([`super::atomic`]), which replaces a link rather than following it.

use std::fs::{File, OpenOptions};
use std::io::{self, Read};
use std::path::Path;

/// The most bytes a results manifest (`results.sha256`) may have: about
/// ten thousand lines, where grindmc writes a dozen.
pub(crate) const MAX_MANIFEST_BYTES: u64 = 1 << 20;
/// The most bytes of a small state file (a batch's checksums, the working
/// folder's manifest, the lock's holder).
pub(crate) const MAX_STATE_BYTES: u64 = 64 << 10;

fn refused(why: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidInput, why)
}

/// Refuses `path` when it is a symbolic link, or exists and is not a
/// regular file; `Ok(false)` when it does not exist.
pub(crate) fn check_regular(path: &Path) -> io::Result<bool> {
    let meta = match std::fs::symlink_metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(false),
        Err(e) => return Err(e),
    };
    if meta.file_type().is_symlink() {
        return Err(refused(
            "is a symbolic link; grindmc follows no link in a results folder (remove it)".into(),
        ));
    }
    if !meta.is_file() {
        return Err(refused("is not a regular file (a folder, FIFO or device)".into()));
    }
    Ok(true)
}

/// Refuses `path` when it is a symbolic link or exists and is not a folder.
pub(crate) fn check_folder(path: &Path) -> io::Result<()> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_symlink() => Err(refused(
            "is a symbolic link; grindmc follows no link in a results folder (remove it)".into(),
        )),
        Ok(m) if !m.is_dir() => Err(refused("is not a folder".into())),
        Ok(_) => Ok(()),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(e),
    }
}

/// Options that never follow a link in the last component and never block
/// on opening a FIFO.
pub(crate) fn no_follow(options: &mut OpenOptions) -> &mut OpenOptions {
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK);
    }
    options
}

/// Opens `path` for reading when it is a regular file, not a link.
pub(crate) fn open_regular(path: &Path) -> io::Result<File> {
    if !check_regular(path)? {
        return Err(io::Error::new(io::ErrorKind::NotFound, "no such file"));
    }
    let file = no_follow(OpenOptions::new().read(true)).open(path)?;
    // Checked again on the open file: the name may have been swapped since.
    if !file.metadata()?.is_file() {
        return Err(refused("is not a regular file".into()));
    }
    Ok(file)
}

/// The text of the regular file `path`, refused when it has more than
/// `limit` bytes or is not UTF-8.
pub(crate) fn read_text_limited(path: &Path, limit: u64) -> io::Result<String> {
    let file = open_regular(path)?;
    let len = file.metadata()?.len();
    if len > limit {
        return Err(refused(format!("{len} bytes, more than the {limit} it may have")));
    }
    let mut bytes = Vec::with_capacity(len as usize);
    file.take(limit + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(refused(format!("grew past {limit} bytes while read")));
    }
    String::from_utf8(bytes).map_err(|_| refused("is not UTF-8 text".into()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn links_fifos_folders_and_oversized_text_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("f");
        std::fs::write(&file, "abc").unwrap();
        assert_eq!(read_text_limited(&file, 3).unwrap(), "abc");
        assert!(read_text_limited(&file, 2)
            .unwrap_err()
            .to_string()
            .contains("more than the 2"));
        let folder = dir.path().join("d");
        std::fs::create_dir(&folder).unwrap();
        assert!(open_regular(&folder).is_err());
        assert!(check_folder(&folder).is_ok());
        assert!(check_folder(&file).is_err());
        #[cfg(unix)]
        {
            let link = dir.path().join("l");
            std::os::unix::fs::symlink(&file, &link).unwrap();
            let e = open_regular(&link).unwrap_err().to_string();
            assert!(e.contains("symbolic link"), "{e}");
            assert!(check_folder(&link).is_err());
            let fifo = dir.path().join("p");
            let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
            assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0);
            // Would block for ever if opened and read as a file.
            assert!(open_regular(&fifo)
                .unwrap_err()
                .to_string()
                .contains("not a regular file"));
        }
        assert!(!check_regular(&dir.path().join("missing")).unwrap());
        // Not "missing": a path through a file is an error, not an absent file.
        assert!(check_regular(&file.join("x")).is_err());
    }
}
