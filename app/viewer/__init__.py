"""The viser viewer: 3-D scene, GUI panels, plots, and the callbacks that turn widgets into engine commands."""
