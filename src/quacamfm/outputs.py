"""Safe outputs of the commands: never write into an input, never replace a file that the
command did not write itself, check everything *before* the work.

* :func:`check_output_dir` / :func:`check_output_file`: the checks a command runs before any
  work (an output that is, contains or lies inside an input is refused; a file where a folder
  is wanted, or the reverse, is refused; the folder that would hold the output must be
  writable; a non-empty folder that is not an earlier output of the same command needs
  ``overwrite``). Errors are ``ValueError`` naming the path and the command-line flag.
* :func:`staged_output`: a temporary folder to write the outputs into; on success
  :func:`publish_files` moves them into ``OUT`` file by file. ``OUT`` itself is never replaced
  (its permissions, and every file in it that is not one of the new outputs, stay as they
  are); only a file that the command wrote earlier (``owned``, from its manifest) may be
  replaced or, when the new run does not write it again, removed. An ``OUT`` that does not
  exist yet is created by one rename, atomically.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

__all__ = [
    "OutputError",
    "check_not_input",
    "check_writable",
    "check_output_dir",
    "check_output_file",
    "list_files",
    "publish_files",
    "relax_permissions",
    "staged_output",
]


class OutputError(ValueError):
    """An output path that cannot or must not be written (the message names it)."""


def _resolve(p: str | os.PathLike) -> Path:
    return Path(os.path.abspath(Path(p).expanduser())).resolve()


def _within(inner: Path, outer: Path) -> bool:
    return inner == outer or outer in inner.parents


def check_not_input(out: str | os.PathLike, inputs: Iterable[str | os.PathLike | None],
                    flag: str = "--out") -> None:
    """Refuse an output path that is, contains or lies inside one of ``inputs``."""
    o = _resolve(out)
    given = [inp for inp in inputs if inp is not None]
    for inp in given:
        if o == _resolve(inp):
            raise OutputError(f"{flag} {out} is an input ({inp}); choose another output path")
    for inp in given:
        i = _resolve(inp)
        if _within(i, o):
            raise OutputError(f"{flag} {out} contains the input {inp}; choose an output folder "
                              "outside the inputs")
        if _within(o, i):
            raise OutputError(f"{flag} {out} lies inside the input {inp}; choose an output "
                              "folder outside the inputs")


def check_writable(path: str | os.PathLike, flag: str = "--out") -> None:
    """The nearest existing folder at or above ``path`` must be a writable folder (every
    component above it that exists must be a folder)."""
    p = Path(path)
    probe = p if p.is_dir() else p.parent
    probe = Path(os.path.abspath(probe))
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise OutputError(f"{flag} {path}: {probe} is a file, not a folder")
    if not os.access(probe, os.W_OK | os.X_OK, effective_ids=os.access in
                     os.supports_effective_ids):
        raise OutputError(f"{flag} {path}: cannot write there, the folder {probe} is not "
                          "writable (permission denied)")


def list_files(root: str | os.PathLike) -> list[str]:
    """Every file under ``root`` as a sorted POSIX path relative to it."""
    root = Path(root)
    out = []
    for dirpath, _dirs, files in os.walk(root):
        for f in files:
            out.append(Path(dirpath, f).relative_to(root).as_posix())
    return sorted(out)


def check_output_dir(
    out: str | os.PathLike,
    *,
    inputs: Iterable[str | os.PathLike | None] = (),
    owned: Iterable[str] | None = None,
    names: Iterable[str] = (),
    overwrite: bool = False,
    flag: str = "--out",
    what: str = "output",
) -> Path:
    """Checks of an output folder before any work; returns ``Path(out)``.

    Args:
        inputs: paths the command reads (refused: ``out`` is, contains or lies in one).
        owned: relative paths of the files an earlier run of this command wrote into ``out``
            (read from its manifest); ``None`` when ``out`` holds no earlier output.
        names: relative paths this run is known to write: one that exists in ``out`` and is
            not ``owned`` is refused, whatever ``overwrite`` says.
        overwrite: allow a non-empty ``out`` that is not an earlier output (its other files
            are kept).
        what: the kind of output in messages (e.g. "`quacamfm predict` export").
    """
    out_p = Path(out)
    if out_p.exists() and not out_p.is_dir():
        raise OutputError(f"{flag} {out} is a file, not a directory")
    check_not_input(out_p, inputs, flag)
    check_writable(out_p, flag)
    if out_p.is_dir():
        entries = [e for e in out_p.iterdir()]
        if entries and owned is None and not overwrite:
            raise OutputError(f"{flag} {out} is not empty and is not an earlier {what}; pass "
                              "--overwrite to write into it (its other files are kept) or "
                              "choose an empty folder")
        own = set(owned or ())
        for rel in names:
            if (out_p / rel).exists() and rel not in own:
                raise OutputError(f"{flag} {out}: {out_p / rel} exists and was not written by "
                                  f"an earlier {what}; it is never replaced: move it away or "
                                  "choose another folder")
    return out_p


def check_output_file(
    path: str | os.PathLike,
    *,
    inputs: Iterable[str | os.PathLike | None] = (),
    overwrite: bool = False,
    flag: str = "OUT",
    replaceable: bool = False,
    overwrite_flag: str | None = "--overwrite",
    example: str = "out",
) -> Path:
    """Checks of an output file before any work; returns ``Path(path)``.

    An existing file is refused unless ``overwrite`` or ``replaceable`` (the caller found it
    to be an earlier output of the same command); ``overwrite_flag`` is the flag named in the
    message (``None``: the command has none, a foreign file is never replaced)."""
    p = Path(path)
    if p.is_dir():
        raise OutputError(f"{flag} {path} is a folder; give a file name (e.g. "
                          f"{p / example})")
    check_not_input(p, inputs, flag)
    check_writable(p, flag)
    if p.exists() and not (overwrite or replaceable):
        how = (f"pass {overwrite_flag} to replace it or choose another name" if overwrite_flag
               else "it was not written by this command and is never replaced: choose another "
               "name")
        raise OutputError(f"{flag} {path} exists; {how}")
    return p


def relax_permissions(root: str | os.PathLike) -> None:
    """Temporary files and folders are created private (0600/0700); outputs are ordinary
    files: make them readable like any file written with the process umask."""
    umask = os.umask(0)
    os.umask(umask)
    for dirpath, _dirs, fnames in os.walk(root):
        os.chmod(dirpath, 0o777 & ~umask)
        for f in fnames:
            os.chmod(os.path.join(dirpath, f), 0o666 & ~umask)


def publish_files(tmp: str | os.PathLike, out: str | os.PathLike,
                  owned: Iterable[str] = (), flag: str = "--out") -> list[str]:
    """Move every file under ``tmp`` into ``out``; returns their relative paths.

    ``out`` absent: ``tmp`` is renamed to ``out`` (atomic). ``out`` present: each file is
    moved in by ``os.replace`` (atomic per file), sub-folders created as needed; a file of
    ``out`` is replaced only if it is in ``owned``, and the ``owned`` files this run does not
    write again are removed (with folders they leave empty). Nothing else in ``out`` changes,
    nor ``out``'s own permissions. Collisions are checked before anything moves.
    """
    tmp, out = Path(tmp), Path(out)
    new = list_files(tmp)
    if not out.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
        os.replace(tmp, out)
        return new
    own = set(owned)
    for rel in new:
        dst = out / rel
        for parent in list(Path(rel).parents)[:-1]:
            if (out / parent).exists() and not (out / parent).is_dir():
                raise OutputError(f"{flag} {out}: {out / parent} is a file where a folder is "
                                  "needed; move it away")
        if dst.is_dir() or (dst.exists() and rel not in own):
            raise OutputError(f"{flag} {out}: {dst} exists and was not written by this "
                              "command earlier; it is never replaced: move it away")
    for rel in new:
        dst = out / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        os.replace(tmp / rel, dst)
    written = set(new)
    for rel in sorted(own - written):
        stale = out / rel
        if stale.is_file() and not stale.is_symlink():
            stale.unlink()
            d = stale.parent
            while d != out and d.is_dir() and not any(d.iterdir()):
                d.rmdir()
                d = d.parent
    return new


@contextlib.contextmanager
def staged_output(out: str | os.PathLike, owned: Iterable[str] = (),
                  flag: str = "--out") -> Iterator[Path]:
    """Yield a temporary folder; on success its files are published into ``out``
    (:func:`publish_files`, permissions relaxed to the umask's); on failure it is removed and
    ``out`` is untouched. The folder lies beside ``out`` when ``out`` does not exist (so the
    final rename is atomic), inside it (hidden) otherwise."""
    out = Path(out)
    if out.is_dir():
        base, prefix = out, ".quacamfm-tmp-"
    else:
        out.parent.mkdir(parents=True, exist_ok=True)
        base, prefix = out.parent, f".{out.name}."
    try:
        tmp = Path(tempfile.mkdtemp(prefix=prefix, suffix=".tmp", dir=base))
    except PermissionError:
        raise OutputError(f"{flag} {out}: cannot write into {base} (permission denied)") from None
    try:
        yield tmp
        relax_permissions(tmp)
        publish_files(tmp, out, owned, flag)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
