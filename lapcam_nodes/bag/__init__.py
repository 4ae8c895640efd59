"""rosbag2-compatible MCAP bags without rosbag2: writer, tolerant reader, recovery, CLI.

See writer.BagWriter, reader.BagReader, recover.recover and ``python -m lapcam_nodes.bag.cli``.
"""

from .reader import BagReader, RawMessage, ReadReport, TopicInfo, to_plain
from .recover import RecoverReport, recover
from .schema import (
    BagCorruptError,
    BagEmptyError,
    BagError,
    BagExistsError,
    BagNotFoundError,
    BagTruncatedError,
    SchemaNotFoundError,
    installed_type_hash,
    schema_text,
)
from .writer import BagWriter, normalize_qos, qos_from_rclpy, qos_profile, qos_to_yaml

__all__ = [
    "BagWriter", "BagReader", "RawMessage", "ReadReport", "TopicInfo", "to_plain",
    "recover", "RecoverReport",
    "BagError", "BagCorruptError", "BagEmptyError", "BagExistsError", "BagNotFoundError",
    "BagTruncatedError", "SchemaNotFoundError",
    "schema_text", "installed_type_hash",
    "qos_profile", "qos_from_rclpy", "normalize_qos", "qos_to_yaml",
]
