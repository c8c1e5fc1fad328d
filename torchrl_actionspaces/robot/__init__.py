"""The arm beneath the tasks and the controllers: its model, tools and scenes (`arm`,
the MJCF files in `assets/`) and the rotation maps both use (`rotations`). Imports
nothing of the package but `errors`."""
