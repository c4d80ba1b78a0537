// The translation unit of a precompiled-header donor target (cmake/FroPrecompiledHeaders.cmake): the
// target exists only to build the header its group reuses.
