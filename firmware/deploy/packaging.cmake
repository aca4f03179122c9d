# The Debian packages (scripts/package.sh; docs/deploy.md): linetrack (the application, its
# configurations as conffiles, the service, the udev rule), linetrack-drivesim (the CiA 402
# drive simulator and its unit) and linetrack-robotsim (the RSI robot controller simulator).
# CPack's DEB generator; dpkg-shlibdeps computes the shared-library dependencies.

set(LINETRACK_DEPLOY_DIR ${PROJECT_SOURCE_DIR}/firmware/deploy)
set(LINETRACK_PKG_DIR ${PROJECT_BINARY_DIR}/package-files)
file(MAKE_DIRECTORY ${LINETRACK_PKG_DIR}/etc)

install(TARGETS linetrack RUNTIME DESTINATION bin COMPONENT linetrack)
install(TARGETS linetrack-drivesim RUNTIME DESTINATION bin COMPONENT drivesim)
install(TARGETS linetrack-robotsim RUNTIME DESTINATION bin COMPONENT robotsim)

# The shipped configurations under /etc/linetrack/, their data files' paths made absolute (the
# models and RSI files live under /usr/share/linetrack/; a relative path is taken from the
# configuration's directory).
file(GLOB linetrack_configs CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/config/*.yaml)
set(linetrack_conffiles "")
foreach(cfg ${linetrack_configs})
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${cfg})
  file(READ ${cfg} text)
  string(REPLACE "feedforward_file: feedforward/"
    "feedforward_file: /usr/share/linetrack/feedforward/" text "${text}")
  string(REPLACE "config_file: rsi/" "config_file: /usr/share/linetrack/rsi/" text "${text}")
  string(REPLACE "model_file: arm/" "model_file: /usr/share/linetrack/arm/" text "${text}")
  get_filename_component(name ${cfg} NAME)
  file(WRITE ${LINETRACK_PKG_DIR}/etc/${name} "${text}")
  install(FILES ${LINETRACK_PKG_DIR}/etc/${name} DESTINATION /etc/linetrack COMPONENT linetrack)
  string(APPEND linetrack_conffiles "/etc/linetrack/${name}\n")
endforeach()
# CPack does not mark files under /etc as conffiles by itself.
file(WRITE ${LINETRACK_PKG_DIR}/conffiles "${linetrack_conffiles}")
install(DIRECTORY ${PROJECT_SOURCE_DIR}/config/feedforward ${PROJECT_SOURCE_DIR}/config/rsi
  ${PROJECT_SOURCE_DIR}/config/arm DESTINATION share/linetrack COMPONENT linetrack)
install(FILES ${LINETRACK_DEPLOY_DIR}/linetrack@.service DESTINATION /lib/systemd/system
  COMPONENT linetrack)
install(FILES ${LINETRACK_DEPLOY_DIR}/debian/linetrack.lintian-overrides
  DESTINATION share/lintian/overrides RENAME linetrack COMPONENT linetrack)
install(FILES ${LINETRACK_DEPLOY_DIR}/60-linetrack.rules DESTINATION /lib/udev/rules.d
  COMPONENT linetrack)
install(FILES ${LINETRACK_DEPLOY_DIR}/linetrack-drivesim@.service
  DESTINATION /lib/systemd/system COMPONENT drivesim)

# Man pages from each executable's own --help and --version (help2man), so they cannot drift
# from the options; the sections help2man cannot know come from the .h2m files.
set(linetrack_man_files "")
foreach(exe IN ITEMS linetrack linetrack-drivesim linetrack-robotsim)
  if(exe STREQUAL "linetrack")
    set(h2m ${LINETRACK_DEPLOY_DIR}/linetrack.h2m)
    set(what "camera-guided fast line tracking for industrial robots")
    set(component linetrack)
  elseif(exe STREQUAL "linetrack-drivesim")
    set(h2m ${LINETRACK_DEPLOY_DIR}/linetrack-sim.h2m)
    set(what "six simulated CiA 402 drives on a CAN interface")
    set(component drivesim)
  else()
    set(h2m ${LINETRACK_DEPLOY_DIR}/linetrack-sim.h2m)
    set(what "a simulated robot controller behind KUKA RSI")
    set(component robotsim)
  endif()
  set(man ${LINETRACK_PKG_DIR}/${exe}.1)
  add_custom_command(OUTPUT ${man}.gz
    COMMAND help2man --no-info --no-discard-stderr --include=${h2m} --name=${what}
      --output=${man} $<TARGET_FILE:${exe}>
    COMMAND gzip -9nf ${man}
    DEPENDS ${exe} ${h2m} VERBATIM)
  list(APPEND linetrack_man_files ${man}.gz)
  install(FILES ${man}.gz DESTINATION share/man/man1 COMPONENT ${component})
endforeach()
add_custom_target(linetrack_man ALL DEPENDS ${linetrack_man_files})

# Each package's /usr/share/doc: the copyright, a Debian changelog (this build), the docs.
string(TIMESTAMP linetrack_build_date "%a, %d %b %Y %H:%M:%S +0000" UTC)
set(LINETRACK_MAINTAINER "linetrack developers <linetrack@linetrack.invalid>")
foreach(pkg IN ITEMS linetrack linetrack-drivesim linetrack-robotsim)
  if(pkg STREQUAL "linetrack")
    set(component linetrack)
  elseif(pkg STREQUAL "linetrack-drivesim")
    set(component drivesim)
  else()
    set(component robotsim)
  endif()
  file(WRITE ${LINETRACK_PKG_DIR}/${pkg}.changelog
    "${pkg} (${PROJECT_VERSION}) unstable; urgency=medium\n\n"
    "  * Built from ${LINETRACK_VERSION_TEXT}.\n\n"
    " -- ${LINETRACK_MAINTAINER}  ${linetrack_build_date}\n")
  add_custom_command(OUTPUT ${LINETRACK_PKG_DIR}/${pkg}/changelog.gz
    COMMAND ${CMAKE_COMMAND} -E make_directory ${LINETRACK_PKG_DIR}/${pkg}
    COMMAND gzip -9nc ${LINETRACK_PKG_DIR}/${pkg}.changelog > ${LINETRACK_PKG_DIR}/${pkg}/changelog.gz
    DEPENDS ${LINETRACK_PKG_DIR}/${pkg}.changelog)
  list(APPEND linetrack_man_files ${LINETRACK_PKG_DIR}/${pkg}/changelog.gz)
  install(FILES ${LINETRACK_DEPLOY_DIR}/debian/copyright ${LINETRACK_PKG_DIR}/${pkg}/changelog.gz
    DESTINATION share/doc/${pkg} COMPONENT ${component})
endforeach()
add_custom_target(linetrack_changelogs ALL DEPENDS ${linetrack_man_files})
install(FILES ${PROJECT_SOURCE_DIR}/README.md DESTINATION share/doc/linetrack COMPONENT linetrack)
file(GLOB linetrack_docs ${PROJECT_SOURCE_DIR}/docs/*.md)
install(FILES ${linetrack_docs} DESTINATION share/doc/linetrack COMPONENT linetrack)

set(CPACK_GENERATOR DEB)
set(CPACK_PACKAGE_NAME linetrack)
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_PACKAGE_CONTACT "${LINETRACK_MAINTAINER}")
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
set(CPACK_DEB_COMPONENT_INSTALL ON)
set(CPACK_COMPONENTS_ALL linetrack drivesim robotsim)
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
set(CPACK_DEBIAN_PACKAGE_SECTION science)
set(CPACK_DEBIAN_PACKAGE_PRIORITY optional)
set(CPACK_DEBIAN_PACKAGE_CONTROL_STRICT_PERMISSION TRUE)
set(CPACK_STRIP_FILES TRUE)
set(CPACK_DEBIAN_LINETRACK_PACKAGE_NAME linetrack)
set(CPACK_DEBIAN_DRIVESIM_PACKAGE_NAME linetrack-drivesim)
set(CPACK_DEBIAN_ROBOTSIM_PACKAGE_NAME linetrack-robotsim)
set(CPACK_DEBIAN_LINETRACK_PACKAGE_DEPENDS "adduser")
# The simulators read the cell configurations of /etc/linetrack and run as its user.
set(CPACK_DEBIAN_DRIVESIM_PACKAGE_DEPENDS "linetrack (= ${PROJECT_VERSION})")
set(CPACK_DEBIAN_ROBOTSIM_PACKAGE_DEPENDS "linetrack (= ${PROJECT_VERSION})")
# CPack indents the extended description's lines itself.
set(CPACK_DEBIAN_LINETRACK_DESCRIPTION "camera-guided fast line tracking for industrial robots
A real-time controller that follows an unknown curved line (a cable, a seam, a
workpiece edge) with a camera near the robot's tool at 0.7 m/s and faster,
keeping the line in the middle of the image, and calibrates itself from the
task. It reaches the robot through KUKA RSI or CiA 402 drives over SocketCAN
and takes GigE Vision or V4L2 frames stamped by a GPIO hardware trigger.")
set(CPACK_DEBIAN_DRIVESIM_DESCRIPTION "simulated CiA 402 drives for linetrack
Six CiA 402 drives in cyclic synchronous position mode on a SocketCAN
interface, moving the simulated arm of a linetrack cell configuration, with
fault injection (lost TPDOs, EMCY, heartbeat loss).")
set(CPACK_DEBIAN_ROBOTSIM_DESCRIPTION "simulated KUKA RSI robot controller for linetrack
A robot controller behind KUKA's Robot Sensor Interface on loopback: it clocks
the loop with its interpolation cycle, moves the simulated arm of a linetrack
cell configuration, and injects the faults of a real network and controller.")
set(CPACK_DEBIAN_LINETRACK_PACKAGE_CONTROL_EXTRA
  ${LINETRACK_DEPLOY_DIR}/debian/postinst ${LINETRACK_DEPLOY_DIR}/debian/prerm
  ${LINETRACK_DEPLOY_DIR}/debian/postrm ${LINETRACK_PKG_DIR}/conffiles)
include(CPack)
