//! NYU toolbox colorization fill (`fill_depth_colorization.m`), in progress.
