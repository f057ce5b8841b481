"""The live view: a run served to Foxglove while it runs (`python -m dqpid.services.live`).

- `service`: `main(argv)`, the subscription on `dqpid/<run>/**` around `dqpid.live_view.LiveView`
  and the Foxglove SDK's WebSocket server (`foxglove_sink`).
"""
