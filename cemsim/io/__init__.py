"""The boundary of cemsim: reading input files with limits, checking their values, writing outputs atomically,
and turning SIGINT/SIGTERM into a clean end of the run.

- :mod:`cemsim.io.files`: shipped data folders; bounded regular-file reads (FIFOs, devices, oversized files refused);
  bounded TOML (nesting depth, value count);
- :mod:`cemsim.io.checks`: keys, numbers within sane magnitudes, integers, booleans, text, each error naming the file
  and key;
- :mod:`cemsim.io.atomic`: outputs written to a temporary file and renamed into place, or a staged folder moved in
  together;
- :mod:`cemsim.io.signals`: SIGINT/SIGTERM raised as :class:`~cemsim.errors.Interrupted`; a watch for libraries that
  swallow Ctrl-C (exudyn).

A low module: it imports only :mod:`cemsim.errors`, and every stage may import it.
"""

from cemsim.io.atomic import atomic_open, atomic_path, staged_folder, write_bytes, write_text
from cemsim.io.checks import boolean, check_keys, integer, number, text
from cemsim.io.files import check_regular, data_dir, read_bytes, read_text, read_toml

__all__ = ["atomic_open", "atomic_path", "boolean", "check_keys", "check_regular", "data_dir", "integer", "number",
           "read_bytes", "read_text", "read_toml", "staged_folder", "text", "write_bytes", "write_text"]
