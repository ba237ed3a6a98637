"""Read a run.mcap with the reference Python reader (the `mcap` package) and
print what it holds as JSON lines, for tests/loops/mcap.rs to check against the
run's CSV files.

    mcap_read.py FILE indexed   # a closed file, through its summary section
    mcap_read.py FILE stream    # any file, record by record to its end

One line per channel: {"channel": topic, "schema": name, "schema_encoding",
"message_encoding", "schema_text"}; one per message: {"topic", "log_time",
"publish_time", "sequence", "data": the decoded JSON}; the last line:
{"end": "complete" | "truncated", "error": text or null, "statistics": the
summary's counts or null}.
"""

import json
import sys

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader


def main(path, mode):
    out = sys.stdout
    seen = set()
    end = {"end": "complete", "error": None, "statistics": None}
    with open(path, "rb") as f:
        if mode == "indexed":
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                raise SystemExit("no summary section")
            st = summary.statistics
            end["statistics"] = {
                "message_count": st.message_count,
                "channel_count": st.channel_count,
                "chunk_count": st.chunk_count,
                "channel_message_counts": {
                    summary.channels[k].topic: v for k, v in st.channel_message_counts.items()
                },
            }
            messages = reader.iter_messages(log_time_order=False)
        else:
            # Without an index the reader must not sort (that would read the
            # whole file before the first message): file order is tick order.
            messages = NonSeekingReader(f).iter_messages(log_time_order=False)
        try:
            for schema, channel, message in messages:
                if channel.id not in seen:
                    seen.add(channel.id)
                    out.write(json.dumps({
                        "channel": channel.topic,
                        "schema": schema.name,
                        "schema_encoding": schema.encoding,
                        "message_encoding": channel.message_encoding,
                        "schema_text": schema.data.decode(),
                    }) + "\n")
                out.write(json.dumps({
                    "topic": channel.topic,
                    "log_time": message.log_time,
                    "publish_time": message.publish_time,
                    "sequence": message.sequence,
                    "data": json.loads(message.data),
                }) + "\n")
        except (McapError, EOFError) as e:
            if mode == "indexed":
                raise
            end = {"end": "truncated", "error": f"{type(e).__name__}: {e}", "statistics": None}
    out.write(json.dumps(end) + "\n")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
