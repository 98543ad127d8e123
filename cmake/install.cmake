# Install the header, the library and a CMake package: find_package(clbvh) + clbvh::clbvh.
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

install(TARGETS clbvh EXPORT clbvh-targets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
        RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY ${PROJECT_SOURCE_DIR}/lib/include/clbvh DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
if(TARGET clbvh_cli)
  install(TARGETS clbvh_cli RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
endif()
install(EXPORT clbvh-targets NAMESPACE clbvh:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/clbvh)
configure_package_config_file(${PROJECT_SOURCE_DIR}/cmake/clbvh-config.cmake.in
  ${PROJECT_BINARY_DIR}/clbvh-config.cmake INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/clbvh)
write_basic_package_version_file(${PROJECT_BINARY_DIR}/clbvh-config-version.cmake
  COMPATIBILITY SameMajorVersion)
install(FILES ${PROJECT_BINARY_DIR}/clbvh-config.cmake ${PROJECT_BINARY_DIR}/clbvh-config-version.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/clbvh)
