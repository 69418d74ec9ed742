"""Reading the user's files and writing the outputs, with one-line errors naming the file.

Every input (parameters, load curve, mapping, scenario, profiles, ECU program) is read
through ``read_text`` or ``read_toml``: a missing file, a directory, a file that is not UTF-8,
one too large, a TOML syntax error or nesting too deep for the reader are each a
``ConfigError`` naming the file, never a traceback. ``check_keys`` refuses a key a table does
not define.

Every output is written through ``Output``: to a temporary name beside the target, renamed
over it only when the run ends well, so that a failed or killed run leaves an earlier file
as it was (``check_outputs`` refuses an output that names an input or another output).
"""

import functools
import os
import pickle
import stat
import tempfile
import tomllib
from collections.abc import Iterable
from pathlib import Path

from epc_hil.errors import ConfigError

MAX_INPUT_BYTES = 16 * 2**20  # the largest input file read: a DBC is kB, a load curve too
MAX_TOML_DEPTH = 32  # nested tables and arrays: the formats here use three
_UMASK = os.umask(0o022)
os.umask(_UMASK)  # read once: os.umask can only be read by setting it


def read_text(path, what: str) -> str:
    """The text of ``path`` (UTF-8, a leading byte-order mark dropped); ``what`` names the
    kind of file in the message ("parameter file", "load curve", ...)."""
    path = Path(path)
    try:
        if path.is_dir():
            raise ConfigError(f"{path}: cannot read {what}: it is a directory")
        with open(path, "rb") as f:
            data = f.read(MAX_INPUT_BYTES + 1)
    except FileNotFoundError:
        raise ConfigError(f"{path}: cannot read {what}: no such file") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read {what}: {exc.strerror or exc}") from None
    if len(data) > MAX_INPUT_BYTES:
        raise ConfigError(f"{path}: larger than {MAX_INPUT_BYTES // 2**20} MiB, too large for a {what}")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ConfigError(f"{path}: line {line}: not UTF-8 text (byte 0x{data[exc.start]:02X} at offset "
                          f"{exc.start}); save the {what} as UTF-8") from None


def file_version(path) -> tuple | None:
    """What tells one version of a regular file from another: its real path and stat; None for
    anything else (no such file, a pipe). What is parsed from the file may be kept under it."""
    try:
        st = os.stat(path)
    except (OSError, ValueError):
        return None
    if not stat.S_ISREG(st.st_mode):
        return None
    return os.path.realpath(path), st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns


def kept_per_version(maxsize: int, files: int = 1):
    """``read(path, *args)`` whose results are kept per version of the file (``file_version``),
    or of each of its first ``files`` arguments: every emulator a campaign, a test session or a
    script builds reads the same files, and a parse costs milliseconds. What is not a regular
    file is read every time, which says what is wrong with it. What is kept is shared:
    immutable, or copied by the caller."""
    def wrap(read):
        kept = functools.lru_cache(maxsize=maxsize)(lambda versions, *args: read(*args))

        @functools.wraps(read)
        def read_kept(*args):
            versions = tuple(file_version(path) for path in args[:files])
            return read(*args) if None in versions else kept(versions, *args)
        return read_kept
    return wrap


def read_toml(path, what: str) -> dict:
    """The TOML document of ``path``, checked as ``read_text`` does and nested at most
    ``MAX_TOML_DEPTH`` deep; parsed again only when the file changed (``kept_per_version``,
    where a copy of the document costs a tenth of a parse). Each caller gets a document of
    its own to change as it likes."""
    return pickle.loads(_kept_toml(path, what))


@kept_per_version(maxsize=32)
def _kept_toml(path, what: str) -> bytes:
    """The document, pickled: each ``loads`` is a copy of its own."""
    return pickle.dumps(_parse_toml(path, what))


def _parse_toml(path, what: str) -> dict:
    text = read_text(path, what)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{path}: nested too deeply for a {what}") from None
    if _depth(data) > MAX_TOML_DEPTH:
        raise ConfigError(f"{path}: nested more than {MAX_TOML_DEPTH} deep, too deep for a {what}")
    return data


def read_unit_table(path, what: str, units: dict[str, str]) -> dict:
    """A file of ``[key] value, unit, source`` tables (``model/table7.toml``, ``model/clutch.toml``):
    every key known and given in its unit (``units``); the tables as read."""
    data = read_toml(path, what)
    for key, entry in data.items():
        where = f"{path}: [{key}]"
        if key not in units:
            raise ConfigError(f"{where}: unknown parameter")
        if not isinstance(entry, dict) or not {"value", "unit", "source"} <= entry.keys():
            raise ConfigError(f"{where}: needs value, unit and source")
        if entry["unit"] != units[key]:
            raise ConfigError(f"{where}: unit must be {units[key]!r}, got {entry['unit']!r}")
    return data


def _depth(value) -> int:
    """How deep tables and arrays nest in ``value``, without recursion."""
    deepest, stack = 0, [(value, 0)]
    while stack:
        item, depth = stack.pop()
        children = item.values() if isinstance(item, dict) else item if isinstance(item, list) else None
        if children is not None:
            deepest = max(deepest, depth + 1)
            if deepest > MAX_TOML_DEPTH:
                return deepest
            stack.extend((child, depth + 1) for child in children)
    return deepest


def check_keys(table: dict, allowed: Iterable[str], where: str) -> None:
    """Refuse the first key of ``table`` not in ``allowed``; ``where`` is "FILE: [section]"."""
    allowed = set(allowed)
    unknown = sorted(str(k) for k in table if k not in allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(sorted(allowed))})")


def check_outputs(inputs: dict[str, object], outputs: dict[str, object]) -> None:
    """Refuse an output that is one of the inputs or another output. Both map an option name
    (``--dbc``) to a path or None."""
    seen: dict[str, str] = {}
    for option, path in inputs.items():
        if path is not None:
            seen.setdefault(_identity(path), option)
    for option, path in outputs.items():
        if path is None:
            continue
        key = _identity(path)
        if key in seen:
            raise ConfigError(f"{option} {path}: is also {seen[key]}: an output may not name an input "
                              "or another output")
        if Path(path).is_dir():
            raise ConfigError(f"{option} {path}: is a directory")
        check_directory(path, option)
        seen[key] = option


def _identity(path) -> str:
    return os.path.realpath(os.fspath(path))


def check_directory(path, option: str = "") -> None:
    """Refuse an output whose directory does not exist or cannot be written (read-only)."""
    directory = Path(path).parent
    label = f"{option + ' ' if option else ''}{path}"
    if not directory.is_dir():
        raise ConfigError(f"{label}: no such directory {directory}")
    if not os.access(directory, os.W_OK):
        raise ConfigError(f"{label}: cannot write in {directory}")


class Output:
    """One output file, written under a temporary name in its directory and renamed over
    ``path`` by ``commit``; ``discard`` (or a run that never commits) removes the temporary
    file and leaves ``path`` untouched.

    The temporary name is ``.STEM~partial-XXXXXXXX.SUFFIX``: hidden, and with the target's
    suffix (both of ``.asc.gz``), which is what picks a writer's format."""

    def __init__(self, path, option: str = ""):
        self.path = Path(path)
        self.label = f"{option} {self.path}" if option else str(self.path)
        check_directory(self.path, option)
        name = self.path.name
        tail = "".join(self.path.suffixes[-2:]) if self.path.suffix.lower() == ".gz" else self.path.suffix
        stem = name[: len(name) - len(tail)].replace(".", "_")
        try:
            fd, temp = tempfile.mkstemp(prefix=f".{stem}~partial-", suffix=tail, dir=self.path.parent)
        except OSError as exc:
            raise ConfigError(f"{self.label}: cannot write here: {exc.strerror or exc}") from None
        os.close(fd)
        self.temp = Path(temp)

    def fail(self, exc: OSError) -> ConfigError:
        """The one-line error of a failed write (a full disk, a lost mount)."""
        return ConfigError(f"{self.label}: cannot write: {exc.strerror or exc}")

    def commit(self) -> None:
        """Move the finished file into place; a file that was there is replaced only now."""
        try:
            os.chmod(self.temp, 0o666 & ~_UMASK)  # mkstemp makes it 0600
            os.replace(self.temp, self.path)
        except OSError as exc:
            self.discard()
            raise self.fail(exc) from None

    def discard(self) -> None:
        try:
            os.unlink(self.temp)
        except FileNotFoundError:
            pass


def write_file(path, data: str | bytes, option: str = "") -> None:
    """Write ``data`` (text as UTF-8) to ``path`` through an ``Output``: all of it, or the old
    file kept."""
    out = Output(path, option)
    try:
        out.temp.write_bytes(data.encode("utf-8") if isinstance(data, str) else data)
    except OSError as exc:
        out.discard()
        raise out.fail(exc) from None
    out.commit()


def pyplot(option: str = "--plot"):
    """matplotlib's pyplot, drawing to files only (no display needed); a ``ConfigError`` naming
    ``option`` where matplotlib, an optional extra, is not installed."""
    try:
        import matplotlib
    except ImportError:
        raise ConfigError(f"{option} needs matplotlib (pip install 'epc-hil[plot]')") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path, option: str = "--plot", dpi: int = 110) -> None:
    """Save a matplotlib figure through an ``Output`` (the suffix picks the format) and close it."""
    import matplotlib.pyplot as plt

    out = Output(path, option)
    try:
        fig.savefig(out.temp, dpi=dpi)
    except OSError as exc:
        out.discard()
        raise out.fail(exc) from None
    finally:
        plt.close(fig)
    out.commit()
