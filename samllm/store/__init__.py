"""Reading and writing unified recordings: Parquet folders and MCAP files, atomically, with validation."""

from samllm.store.atomic import atomic_dir, atomic_file
from samllm.store.loader import load_recording
from samllm.store.mcap_reader import read_mcap
from samllm.store.mcap_writer import save_mcap
from samllm.store.parquet import read_parquet, save_parquet

__all__ = [
    "atomic_dir",
    "atomic_file",
    "load_recording",
    "read_mcap",
    "read_parquet",
    "save_mcap",
    "save_parquet",
]
