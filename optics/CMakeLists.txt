# optics/: eye and camera models, rays, pupil swim. Knows no other module of ours but core/.
fro_module(optics DEPS fro::core Eigen3::Eigen)
