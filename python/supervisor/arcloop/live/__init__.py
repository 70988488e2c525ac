"""The operator's view of a build: a Foxglove live server and an MCAP recording, fed by one observer.

The data flow (every arrow is a call on :class:`arcloop.live.observer.BuildObserver`):

    arcloop.loop.build.Build --build_started/layer_done/status/build_finished--+
    arcloop.loop.store.BuildStore.on_event --event-----------------------------+--> Guarded (never raises)
    arcloop.live.cell_feed (Zenoh: camera/frame, flame/observation,            |      |
                            robot/state) --frame/flame/robot_state-------------+      v
                                                                       Queued (bounded, drops and counts)
                                                                              |  one worker thread each
                                                      FoxglovePublisher (live server context)
                                                      FoxglovePublisher (MCAP recording context)

The build calls the observer only through :class:`~arcloop.live.observer.Guarded`, whose calls put
the data on a bounded queue and return: a slow or failing live view drops (and counts) messages, it
never blocks or stops a layer. :mod:`arcloop.live.session` starts and stops the whole thing.
"""
