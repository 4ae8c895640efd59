"""speech_audio: audio (topic or microphone) -> offline recognition -> text on /lapcam/voice/text.

The optional audio path of the surgeon's voice override.  It only produces text:
recognised commands are published as std_msgs/String on /lapcam/voice/text, where
speech_override parses them with the same closed vocabulary as typed text
(`scripts/say.sh "closer"`).  Rejected audio (silence, talk that is not a command,
low confidence) publishes nothing on that topic.

Audio in, on ``audio_topic`` (default /lapcam/voice/audio), mono PCM at
``sample_rate`` Hz (default 16000; any rate works, it is resampled to 16 kHz):

- ``audio_encoding: int16`` (default): std_msgs/Int16MultiArray, ``data`` = samples.
- ``audio_encoding: uint8``: std_msgs/UInt8MultiArray, ``data`` = little-endian int16
  bytes (an odd trailing byte is kept for the next message).

By default messages are chunks of a continuous stream (any size; 20-100 ms is
typical) and an energy endpointer (lapcam_nodes.core.asr.EnergyEndpointer) cuts them
into utterances: speech starts 10 dB above the tracked noise floor and ends after
0.5 s of quiet.  With ``utterance_per_message: true`` every message is one complete
utterance and is recognised as it is.

``microphone: true`` also records the default input device (python-sounddevice /
PortAudio, ``microphone_device`` to pick another).  When the module, PortAudio or a
device is missing, the node logs a warning and keeps serving the topic.

Diagnostics (what was heard or why it was rejected, confidence, latency) go to
``asr_topic`` (/lapcam/voice/asr, std_msgs/String, JSON) and the log.  Recognition runs
in a worker thread, so audio callbacks never wait for the decoder; when it falls
behind, the oldest pending utterance is dropped (and logged).
"""
from __future__ import annotations

import json
import queue
import threading
import time

import numpy as np
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Int16MultiArray, String, UInt8MultiArray

from lapcam_nodes import topics
from lapcam_nodes.common import OK, RELIABLE_QOS, Health, RateMeter, declare, declare_params, run
from lapcam_nodes.core.asr import AsrParams, CommandRecognizer, EndpointerParams, EnergyEndpointer



class SpeechAudio(Node):
    def __init__(self):
        super().__init__("speech_audio")
        p = declare(self, audio_topic=topics.VOICE_AUDIO, audio_encoding="int16", sample_rate=16000,
                    utterance_per_message=False, text_topic=topics.VOICE_TEXT, asr_topic=topics.VOICE_ASR,
                    microphone=False, microphone_device="", audio_qos_depth=200, max_pending=4,
                    max_message_s=30.0)
        asr = declare_params(self, AsrParams, "asr.")
        endpointer = declare_params(self, EndpointerParams, "endpointer.")
        if p["audio_encoding"] not in ("int16", "uint8"):
            raise ValueError(f"audio_encoding must be 'int16' or 'uint8', got {p['audio_encoding']!r}")
        self.rate = int(p["sample_rate"])
        if not 4000 <= self.rate <= 192000:
            raise ValueError(f"sample_rate {self.rate} out of range 4000..192000")
        self.per_message = bool(p["utterance_per_message"])
        self.max_message_samples = int(float(p["max_message_s"]) * self.rate)
        t0 = time.monotonic()
        self.recognizer = CommandRecognizer(asr)
        self.endpointer = EnergyEndpointer(self.rate, endpointer)
        self._ep_lock = threading.Lock()
        self._odd_byte = b""
        self.text_pub = self.create_publisher(String, p["text_topic"], RELIABLE_QOS)
        self.asr_pub = self.create_publisher(String, p["asr_topic"], RELIABLE_QOS)
        audio_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(p["audio_qos_depth"]),
                               reliability=ReliabilityPolicy.RELIABLE)
        if p["audio_encoding"] == "int16":
            self.create_subscription(Int16MultiArray, p["audio_topic"], self.on_int16, audio_qos)
        else:
            self.create_subscription(UInt8MultiArray, p["audio_topic"], self.on_uint8, audio_qos)
        self._queue: queue.Queue = queue.Queue(maxsize=max(1, int(p["max_pending"])))
        self._stop = threading.Event()
        self._worker = threading.Thread(target=self._work, name="asr", daemon=True)
        self._worker.start()
        self._last_audio = time.monotonic()
        self._idle_flush_s = endpointer.end_silence_s + 0.3
        self.create_timer(0.1, self._flush_if_idle)
        self.utterances, self.heard = RateMeter(60.0), 0
        Health(self, lambda: (OK, f"{self.heard} commands heard", dict(
            utterances=self.utterances.count, heard=self.heard, queued=self._queue.qsize(),
            latency_ms_p50=f"{self.utterances.latency_ms(50):.0f}",
            latency_ms_p99=f"{self.utterances.latency_ms(99):.0f}")))
        self._mic = None
        if p["microphone"]:
            self._open_microphone(str(p["microphone_device"]))
        self.get_logger().info(
            f"speech_audio ready in {time.monotonic() - t0:.1f} s: {p['audio_encoding']} audio on "
            f"{p['audio_topic']} at {self.rate} Hz ({'one utterance per message' if self.per_message else 'stream'}"
            f"{', + microphone' if self._mic is not None else ''}) -> text on {p['text_topic']}")

    # ------------------------------------------------------------------ audio in
    def on_int16(self, msg: Int16MultiArray) -> None:
        self._audio(np.asarray(msg.data, dtype=np.int16))

    def on_uint8(self, msg: UInt8MultiArray) -> None:
        raw = self._odd_byte + bytes(msg.data)
        if len(raw) % 2:
            raw, self._odd_byte = raw[:-1], raw[-1:]
        else:
            self._odd_byte = b""
        self._audio(np.frombuffer(raw, dtype="<i2"))

    def _audio(self, x: np.ndarray) -> None:
        if len(x) == 0:
            return
        self._last_audio = time.monotonic()
        if len(x) > self.max_message_samples:
            self.get_logger().warning(f"audio message of {len(x) / self.rate:.1f} s ignored (max_message_s)")
            return
        if self.per_message:
            self._enqueue(x)
            return
        with self._ep_lock:
            utterances = self.endpointer.feed(x)
        for u in utterances:
            self._enqueue(u)

    def _flush_if_idle(self) -> None:
        """A stream that stops mid-utterance (publisher gone, mic muted) still gets it recognised."""
        if self.per_message or time.monotonic() - self._last_audio < self._idle_flush_s:
            return
        with self._ep_lock:
            utterances = self.endpointer.flush() if self.endpointer.in_speech else []
        for u in utterances:
            self._enqueue(u)

    def _enqueue(self, x: np.ndarray) -> None:
        while True:
            try:
                self._queue.put_nowait(x)
                return
            except queue.Full:
                try:
                    self._queue.get_nowait()
                    self.get_logger().warning("recognition is behind: dropped the oldest pending utterance")
                except queue.Empty:
                    pass

    # ------------------------------------------------------------------ recognition
    def _work(self) -> None:
        while not self._stop.is_set():
            try:
                x = self._queue.get(timeout=0.2)
            except queue.Empty:
                continue
            try:
                self._recognize(x)
            except Exception as exc:  # a bug here must not kill the worker
                self.get_logger().error(f"recognition failed: {type(exc).__name__}: {exc}")

    def _recognize(self, x: np.ndarray) -> None:
        d = self.recognizer.recognize_detailed(x, self.rate)
        info = dict(text=d.text, hypothesis=d.hypothesis, confidence=round(d.confidence, 3),
                    latency_ms=round(d.latency_ms, 1), speech_s=round(d.speech_s, 2), reason=d.reason)
        self.asr_pub.publish(String(data=json.dumps(info)))
        self.utterances.tick(d.latency_ms)
        if d.text:
            self.heard += 1
            self.text_pub.publish(String(data=d.text))
            self.get_logger().info(f"heard {d.text!r} (confidence {d.confidence:.2f}, {d.latency_ms:.0f} ms)")
        else:
            self.get_logger().info(f"rejected audio: {d.reason}" + (f" (best match {d.hypothesis!r})"
                                                                   if d.hypothesis else ""))

    # ------------------------------------------------------------------ microphone
    def _open_microphone(self, device: str) -> None:
        try:
            import sounddevice
        except Exception as exc:  # ImportError, or OSError when PortAudio is missing
            self.get_logger().warning(f"microphone disabled: python-sounddevice unusable ({exc})")
            return
        try:
            dev = int(device) if device.strip().isdigit() else (device or None)
            self._mic = sounddevice.InputStream(samplerate=self.rate, channels=1, dtype="int16", device=dev,
                                                blocksize=int(self.rate * 0.05), callback=self._on_mic)
            self._mic.start()
        except Exception as exc:  # no device, unsupported rate, ...
            self._mic = None
            self.get_logger().warning(f"microphone disabled: no usable input device ({exc})")

    def _on_mic(self, indata, frames, time_info, status) -> None:
        if status:
            self.get_logger().warning(f"microphone: {status}")
        self._audio(np.array(indata[:, 0], dtype=np.int16))

    def close(self) -> None:
        self._stop.set()
        if self._mic is not None:
            try:
                self._mic.stop()
                self._mic.close()
            except Exception:
                pass
            self._mic = None
        if self._worker.is_alive():
            self._worker.join(timeout=2.0)


def main(args=None):
    return run(SpeechAudio, args)


if __name__ == "__main__":
    main()
