# Installation (FHS places under CMAKE_INSTALL_PREFIX) and the Debian package (CPack).
#   cmake --install build --prefix /opt/hilbench     a tree the program finds its data in
#   ./hilbench package                               build-package/hilbench_*.deb (prefix /usr,
#                                                    built for any x86-64, not this CPU alone)
# The installed program finds its data relative to its own prefix (bench/app/src/paths.cpp):
# PREFIX/share/hilbench (profiles, sim, stations, tables, wmm, magnetic/, web/) and its modules in
# PREFIX/lib/hilbench; the environment variables of paths.hpp still override.
include(GNUInstallDirs)
set(HILBENCH_SHARE ${CMAKE_INSTALL_DATADIR}/hilbench)

# Two components: "runtime" (the program, its data, docs, man page, completion) installs under
# any prefix; "service" (/etc/hilbench, /etc/default, the systemd unit) is the package's.
set(CMAKE_INSTALL_DEFAULT_COMPONENT_NAME runtime)
install(TARGETS hilbench RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
# lib/hilbench, never the multiarch libdir: the program looks for its modules in PREFIX/lib/hilbench.
install(TARGETS hilbench_plots hilbench_station_view LIBRARY DESTINATION lib/hilbench)
foreach(d profiles sim stations tables wmm)
  install(DIRECTORY ${HILBENCH_FIXTURES_DIR}/${d} DESTINATION ${HILBENCH_SHARE})
endforeach()
install(DIRECTORY ${HILBENCH_MAGNETIC_DIR}/ DESTINATION ${HILBENCH_SHARE}/magnetic)
install(DIRECTORY ${CMAKE_SOURCE_DIR}/station/web/ DESTINATION ${HILBENCH_SHARE}/web)
install(FILES ${CMAKE_SOURCE_DIR}/README.md DESTINATION ${CMAKE_INSTALL_DOCDIR})
install(DIRECTORY ${CMAKE_SOURCE_DIR}/docs/ DESTINATION ${CMAKE_INSTALL_DOCDIR}/docs)
install(FILES ${HILBENCH_FIXTURES_DIR}/gnss/COPYING.gpsd DESTINATION ${CMAKE_INSTALL_DOCDIR})

# The libraries and their headers for other CMake projects (component "dev", left out of a plain
# `cmake --install` and of the .deb): cmake --install build --component dev --prefix PREFIX, then
# find_package(hilbench) there (cmake/hilbenchConfig.cmake.in; tests/install/consumer uses it).
set(HILBENCH_LIBRARIES hilbench_core hilbench_app hilbench_analysis hilbench_turntable
    hilbench_sensors hilbench_records hilbench_bench)
foreach(lib ${HILBENCH_LIBRARIES})
  string(REPLACE "hilbench_" "" _name ${lib})
  set_target_properties(${lib} PROPERTIES EXPORT_NAME ${_name})
endforeach()
install(TARGETS ${HILBENCH_LIBRARIES} hilbench_version_header EXPORT hilbenchTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT dev EXCLUDE_FROM_ALL)
foreach(d core bench/app analysis turntable sensors records bench)
  install(DIRECTORY ${CMAKE_SOURCE_DIR}/${d}/include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}
          COMPONENT dev EXCLUDE_FROM_ALL)
endforeach()
set(HILBENCH_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/hilbench)
install(EXPORT hilbenchTargets NAMESPACE hilbench:: DESTINATION ${HILBENCH_CMAKE_DIR}
        COMPONENT dev EXCLUDE_FROM_ALL)
include(CMakePackageConfigHelpers)
configure_package_config_file(${CMAKE_SOURCE_DIR}/cmake/hilbenchConfig.cmake.in
  ${CMAKE_BINARY_DIR}/cmake/hilbenchConfig.cmake INSTALL_DESTINATION ${HILBENCH_CMAKE_DIR})
write_basic_package_version_file(${CMAKE_BINARY_DIR}/cmake/hilbenchConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_BINARY_DIR}/cmake/hilbenchConfig.cmake ${CMAKE_BINARY_DIR}/cmake/hilbenchConfigVersion.cmake
        DESTINATION ${HILBENCH_CMAKE_DIR} COMPONENT dev EXCLUDE_FROM_ALL)

# The man page and the bash completion, written by the program from its own parser. The paths in
# its help are the installed ones, and the per-user defaults say ~ rather than the builder's home.
set(HILBENCH_GEN ${CMAKE_BINARY_DIR}/share/generated)
set(HILBENCH_GEN_ENV ${CMAKE_COMMAND} -E env
  HILBENCH_FIXTURES=${CMAKE_INSTALL_FULL_DATADIR}/hilbench HOME=~ --unset=XDG_DATA_HOME)
add_custom_command(
  OUTPUT ${HILBENCH_GEN}/hilbench.1 ${HILBENCH_GEN}/hilbench.bash
  COMMAND ${CMAKE_COMMAND} -E make_directory ${HILBENCH_GEN}
  COMMAND ${HILBENCH_GEN_ENV} $<TARGET_FILE:hilbench> --man > ${HILBENCH_GEN}/hilbench.1
  COMMAND ${HILBENCH_GEN_ENV} $<TARGET_FILE:hilbench> --bash-completion > ${HILBENCH_GEN}/hilbench.bash
  DEPENDS hilbench
  COMMENT "man page and bash completion from the parser")
add_custom_target(hilbench_docs ALL DEPENDS ${HILBENCH_GEN}/hilbench.1 ${HILBENCH_GEN}/hilbench.bash)
install(FILES ${HILBENCH_GEN}/hilbench.1 DESTINATION ${CMAKE_INSTALL_MANDIR}/man1)
install(FILES ${HILBENCH_GEN}/hilbench.bash DESTINATION ${CMAKE_INSTALL_DATADIR}/bash-completion/completions
        RENAME hilbench)

# The station service: /etc/hilbench (the station file and the table's limits, conffiles), a
# systemd unit running `hilbench station` as the hilbench user (made by postinst, in dialout).
file(READ ${HILBENCH_FIXTURES_DIR}/stations/example.yaml HILBENCH_STATION_YAML)
string(REPLACE "table_config: ../tables/example.yaml" "table_config: table.yaml"
       HILBENCH_STATION_YAML "${HILBENCH_STATION_YAML}")
file(WRITE ${CMAKE_BINARY_DIR}/packaging/station.yaml
     "# The station the hilbench-station service serves: edit it for this bench (hilbench doctor\n"
     "# --station-config /etc/hilbench/station.yaml checks it), then: systemctl enable --now\n"
     "# hilbench-station\n${HILBENCH_STATION_YAML}")
install(FILES ${CMAKE_BINARY_DIR}/packaging/station.yaml DESTINATION /etc/hilbench COMPONENT service)
install(FILES ${HILBENCH_FIXTURES_DIR}/tables/example.yaml DESTINATION /etc/hilbench
        RENAME table.yaml COMPONENT service)
install(FILES ${CMAKE_SOURCE_DIR}/packaging/hilbench-station.default DESTINATION /etc/default
        RENAME hilbench-station COMPONENT service)
install(FILES ${CMAKE_SOURCE_DIR}/packaging/hilbench-station.service DESTINATION lib/systemd/system
        COMPONENT service)

# The .deb: Depends from the binaries' shared libraries (dpkg-shlibdeps), plus what is loaded at
# run time by name (libpq5 for PostgreSQL records, xvfb and xauth for the plots' X server,
# adduser for postinst). Nothing of the tests (QEMU, Chromium, PostgreSQL's server, mbpoll).
set(CPACK_GENERATOR DEB)
set(CPACK_PACKAGE_NAME hilbench)
set(CPACK_PACKAGE_CONTACT "hilbench maintainers <hilbench@localhost>")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY
    "hardware-in-the-loop bench for magnetometer/GNSS attitude measurement")
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
set(CPACK_DEBIAN_PACKAGE_SECTION science)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
set(CPACK_DEBIAN_PACKAGE_DEPENDS "libpq5, xvfb, xauth, adduser")
set(CPACK_DEBIAN_PACKAGE_SUGGESTS "postgresql, gpsd-clients")
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
set(CPACK_DEBIAN_PACKAGE_CONTROL_EXTRA
    ${CMAKE_SOURCE_DIR}/packaging/postinst ${CMAKE_SOURCE_DIR}/packaging/prerm
    ${CMAKE_SOURCE_DIR}/packaging/postrm ${CMAKE_SOURCE_DIR}/packaging/conffiles)
set(CPACK_DEBIAN_PACKAGE_CONTROL_STRICT_PERMISSION ON)
include(CPack)
