"""Online monitoring: the HTTP service, its dashboard, and the folder watcher.

The paper's monitoring stage run during machining: each new segment's features update
the tool's moving-window T² chart, compared with the control limit; several successive
points above it raise the alarm. A new tool is taught in on its own first segments.

Service
-------
create_app          -- the FastAPI application (``toolwatch serve``)
ServiceConfig       -- database URL, upload limits, webhook and MQTT outputs, executor
MonitoringEngine    -- scoring, teach-in, tool changes and queries over one database
SegmentResult       -- T², limit, run, alarm state and latency of one segment
TEACH_IN_SEGMENTS   -- default teach-in length: the paper's first two layers (360)

Storage and security
--------------------
Storage             -- SQLAlchemy database (SQLite in WAL mode, or PostgreSQL)
default_url         -- the embedded default SQLite file
issue_token         -- a new API token scoped to one machine (stored hashed)
hash_token          -- the stored digest of a token
UploadLimits        -- upload size and shape limits

Outputs
-------
WebhookNotifier     -- POST alarm onsets as JSON
MqttNotifier        -- retained per-tool state topic and alarm events
EventHub            -- the Server-Sent Events fan-out of one service process

Folder watcher
--------------
FolderWatcher       -- score segment files a DAQ writes into a folder (watchdog)
watch_setup         -- engine and tool life for a trained monitor file
"""

from toolwatch.service._app import ServiceConfig, create_app
from toolwatch.service._auth import hash_token, issue_token
from toolwatch.service._engine import TEACH_IN_SEGMENTS, MonitoringEngine
from toolwatch.service._notify import EventHub, MqttNotifier, WebhookNotifier
from toolwatch.service._results import SegmentResult
from toolwatch.service._storage import Storage, default_url
from toolwatch.service._upload import UploadLimits
from toolwatch.service._watcher import FolderWatcher, watch_setup

__all__ = [
    "TEACH_IN_SEGMENTS", "EventHub", "FolderWatcher", "MonitoringEngine", "MqttNotifier",
    "SegmentResult", "ServiceConfig", "Storage", "UploadLimits", "WebhookNotifier",
    "create_app", "default_url", "hash_token", "issue_token", "watch_setup",
]
