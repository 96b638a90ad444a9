"""Bring phone captures in: photos or a video, an LED map CSV and a phone sensor log -> an
occjax recording (docs/import.md).

    import_capture(out, leds=..., photos=[...] | video=..., sensors=..., ...) -> (path, report)
    read_exif(jpeg) -> {tag: value}; read_sensor_log(path, fmt="auto") -> SensorLog
    read_led_map(csv, units="m", scheme="2fsook") -> [{"id", "position_m", ...}]
"""

from occjax.importer.capture import CaptureImportError, import_capture
from occjax.importer.exif import ExifError, capture_time, image_size, read_exif
from occjax.importer.ledmap import LedMapError, read_led_map
from occjax.importer.sensorlog import FORMATS, SensorLog, SensorLogError, detect_format, read_sensor_log

__all__ = [
    "FORMATS",
    "CaptureImportError",
    "ExifError",
    "LedMapError",
    "SensorLog",
    "SensorLogError",
    "capture_time",
    "detect_format",
    "image_size",
    "import_capture",
    "read_exif",
    "read_led_map",
    "read_sensor_log",
]
