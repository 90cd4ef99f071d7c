"""IMU input: typed, time-aligned recordings from GetSensorData logs, ILC 2.0 path files, phyphox exports and CSV files (plain or .xz/.gz/.bz2)."""
from src.imu.csvfile import PRESETS, CsvLayout, read_csv
from src.imu.ilc import read_ilc
from src.imu.ipin import read_ipin
from src.imu.loader import detect_format, load_recording
from src.imu.phyphox import read_phyphox
from src.imu.recording import Recording
from src.imu.streams import build_recording

__all__ = ["Recording", "load_recording", "detect_format", "read_ipin", "read_ilc", "read_phyphox", "read_csv",
           "CsvLayout", "PRESETS", "build_recording"]
