"""Lab's calls for mrac-recorder's files through the gateway (a mixin of Lab, client.py)."""
import os

import grpc

from .errors import LabError
from .stubs import pb


class RecordingCalls:
    # ---------------------------------------------------------------- recordings
    @staticmethod
    def _recording_name(rec):
        name = rec.name if hasattr(rec, "name") else str(rec)
        return name if name.startswith("recordings/") else "recordings/" + name

    def start_recording(self, label="", request_id=None):
        """Starts a manual recording (mrac-recorder; operator, with the lease): a Recording.

        >>> with lab.lease():
        ...     rec = lab.start_recording("docs")
        >>> rec.label, rec.mode, rec.recording
        ('docs', 'manual', True)
        """
        return self._mutate("StartRecording", pb.StartRecordingRequest(label=label), request_id)

    def stop_recording(self, label="", request_id=None):
        """Stops the manual recording of `label` ("": every one): StopRecordingResponse (reason, names).

        >>> with lab.lease():
        ...     list(lab.stop_recording("docs").names) == [rec.name]
        True
        """
        return self._mutate("StopRecording", pb.StopRecordingRequest(label=label), request_id)

    def recordings(self, page_size=1000):
        """Every recording of the gateway's --recordings directory, newest first (Recording messages).

        >>> rec.name in [r.name for r in lab.recordings()]
        True
        """
        out, token = [], ""
        while True:
            r = self._call("ListRecordings", pb.ListRecordingsRequest(page_size=page_size, page_token=token),
                           timeout=max(self.timeout, 60))
            out.extend(r.recordings)
            token = r.next_page_token
            if not token:
                return out

    def get_recording(self, name):
        """A recording by name (recordings/{file}, the file name, or a Recording).

        >>> r = lab.get_recording(rec.file_name)
        >>> r.name == rec.name, r.complete, r.size_bytes > 0
        (True, True, True)
        """
        return self._call("GetRecording", pb.GetRecordingRequest(name=self._recording_name(name)))

    def recorder_status(self):
        """mrac-recorder's latest status (what it writes, counts, errors).

        >>> lab.recorder_status().lost
        0
        """
        return self._call("GetRecorderStatus", pb.GetRecorderStatusRequest())

    def stream_recording(self, name, offset=0):
        """The raw download: RecordingChunk messages from `offset` to the end.

        >>> chunks = list(lab.stream_recording(rec, offset=0))
        >>> chunks[-1].last, sum(len(c.data) for c in chunks) == lab.get_recording(rec).size_bytes
        (True, True)
        """
        req = pb.DownloadRecordingRequest(name=self._recording_name(name), offset=offset)
        try:
            for c in self.stub.DownloadRecording(req, metadata=self._md):
                yield c
        except grpc.RpcError as e:
            raise LabError(e.code(), e.details(), "DownloadRecording") from None

    def download_recording(self, name, path=None, resume=False):
        """Downloads a recording to `path` (default: its file name here) through `path`.part,
        renamed once complete (size checked); resume=True continues a `path`.part left by an
        interrupted download. Returns the bytes written by this call.

        >>> path = os.path.join(tmp, "docs.mcap")
        >>> lab.download_recording(rec, path) == os.path.getsize(path) == lab.get_recording(rec).size_bytes
        True
        """
        name = self._recording_name(name)
        path = path or name[len("recordings/"):]
        part = path + ".part"
        offset = os.path.getsize(part) if resume and os.path.exists(part) else 0
        written, total, last = 0, None, False
        with open(part, "ab" if offset else "wb") as f:
            for c in self.stream_recording(name, offset):
                if total is None:
                    total = c.total_size
                if c.offset != offset + written or c.total_size != total:
                    raise LabError(grpc.StatusCode.DATA_LOSS, "chunk at offset %d where %d was expected"
                                   % (c.offset, offset + written), "DownloadRecording")
                f.write(c.data)
                written += len(c.data)
                if c.last:
                    last = True
                    break
        size = os.path.getsize(part)
        if not last or size != total:
            raise LabError(grpc.StatusCode.DATA_LOSS, "%d bytes of %s received: %s kept for resume=True"
                           % (size, total, part), "DownloadRecording")
        os.replace(part, path)
        return written
