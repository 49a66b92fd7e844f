# Install rules and CPack (DEB, TGZ).
set(CPACK_PACKAGE_NAME stationreg)
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_PACKAGE_CONTACT "StationReg maintainers <stationreg@localhost>")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "Target-free registration of colour laser-scan stations")
set(CPACK_GENERATOR "DEB;TGZ")
include(CPack)
