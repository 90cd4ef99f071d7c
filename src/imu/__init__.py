"""IMU input: typed, time-aligned recordings from GetSensorData logs, phyphox exports and CSV files."""
from src.imu.csvfile import PRESETS, CsvLayout, read_csv
from src.imu.ipin import read_ipin
from src.imu.loader import detect_format, load_recording
from src.imu.phyphox import read_phyphox
from src.imu.recording import Recording
from src.imu.streams import build_recording

__all__ = ["Recording", "load_recording", "detect_format", "read_ipin", "read_phyphox", "read_csv",
           "CsvLayout", "PRESETS", "build_recording"]
