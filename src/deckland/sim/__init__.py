"""The embedded simulator: world, vehicle, multirotor, gimbal, renderer, lasers, runner.

Main entry points (import from the submodules):

* :func:`deckland.sim.config.load_sim_config` -> :class:`deckland.sim.config.SimConfig`
* :func:`deckland.sim.runner.run_simulation` -> :class:`deckland.sim.runner.SimResult`
* :class:`deckland.sim.render.Renderer` (one frame from any pose, for tests); it draws through
  :class:`deckland.sim.truck_painter.TruckPainter` and :class:`deckland.sim.shadows.ShadowPainter`
  into a :class:`deckland.sim.raster.FrameCanvas`
* :class:`deckland.sim.world.Track` (the road map), :func:`deckland.sim.knowledge.static_knowledge`
* :class:`deckland.sim.deck.DeckGeometry`, :func:`deckland.sim.deck.deck_texture`
"""
