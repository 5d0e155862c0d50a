"""Rendering with Mitsuba 3: the renderer and its autograd op, scenes, cameras, backgrounds, colour, previews."""
