"""Recordings: the recorder (`prl record`) and everything that reads what it wrote.

- `recorder`: the node (checking, counting, the drain); `intake`: the FIFO and liveliness changes it takes in
  batches; `writer`: MCAP files (channels, chunks, metadata, splitting, write errors), each written by
  `mcap_writer` (the mcap library's bytes, a message at a struct pack's cost); `channels`: each key's
  message type and every channel's schema; `derived`: the derived channels (`/scene`, `/tf`, `/plot/uav/K`);
  `scene`: the Foxglove scene of a world state; `live`: the Foxglove WebSocket view.
- `reading`: recordings read (split parts joined, damaged files recovered); `loss`: what a recording lacks, counted
  exactly; `inspect`: `prl inspect`, `prl plot` and `prl replay` of a recording.
"""

PUBLIC = ("recorder", "writer", "mcap_writer", "channels", "reading", "loss", "inspect")
